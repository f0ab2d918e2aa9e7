"""Would another error signal see the model's error where the planner goes?
(docs/results/halfcheetah.md, "Where the penalty is blind").

:func:`~iwvi.evaluation.planned_penalty_check` shows where û, a regression fitted on the
offline data, stays flat: at the pairs a planned policy visits in the model. This module
scores candidate signals for a penalty at the same pairs, against the same truth (the
decoder's one-step NLL of the real next state), without planning with any of them:

- ``u_hat``: the run's û (the penalty it planned with);
- ``decoder_sigma``: ``‖σ(s, a, μ_m)‖``, the decoder's own predicted spread (one model);
- ``ensemble_disagreement``: ``‖std_k loc_k(s, a, μ_m)‖`` over decoders of the run's shape,
  each fitted on a bootstrap of the offline data with the run's encodings ``μ_m``
  (:func:`fit_decoder_ensemble`);
- ``log_ratio``: ``log ŵ(s, a, μ_m)``, the run's last density-ratio fit (where the previous
  policy went in the model, against the offline data).

Example:
    >>> from iwvi.data import collect_offline_dataset
    >>> from iwvi.models import BAMDPModel
    >>> from iwvi.tasks import ViscousPendulum
    >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=2, num_transitions=8)
    >>> model = BAMDPModel(2, 1)
    >>> members = fit_decoder_ensemble(model, data, torch.zeros(2, 1), members=3, steps=5)
    >>> pairs = data.select("observation", "action")
    >>> disagreement(members, pairs, torch.zeros(2, 1)).shape
    torch.Size([2, 8])
"""

from __future__ import annotations

import copy

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from iwvi.evaluation.metrics import auroc, spearman
from iwvi.evaluation.penalty_check import PLACES, PenaltyCheck, task_inputs
from iwvi.models.bamdp import BAMDPModel
from iwvi.models.decoder import GaussianDynamicsNet

__all__ = [
    "SIGNALS",
    "decoder_sigma",
    "disagreement",
    "ensemble_nll",
    "error_signals",
    "fit_decoder_ensemble",
    "signal_summary",
]

SIGNALS = ("u_hat", "decoder_sigma", "ensemble_disagreement", "log_ratio")
"""The candidate error signals :func:`error_signals` can score."""


def _per_task(loc: torch.Tensor, pairs: TensorDictBase) -> torch.Tensor:
    """``μ_m`` ``[M, z_dim]`` expanded over the pairs ``[M, N]`` of each task."""
    return loc.unsqueeze(1).expand(*pairs.batch_size, -1)


@torch.no_grad()
def decoder_sigma(model: BAMDPModel, pairs: TensorDictBase, task_loc: torch.Tensor):
    """``‖σ(s, a, μ_m)‖₂`` of the decoder's predicted ``Δs`` at pairs ``[M, N]`` of task ``m``."""
    _, log_var = model.decoder(pairs["observation"], pairs["action"], _per_task(task_loc, pairs))
    return (0.5 * log_var).exp().norm(dim=-1)


def fit_decoder_ensemble(
    model: BAMDPModel,
    data: TensorDictBase,
    task_loc: torch.Tensor,
    members: int = 5,
    steps: int = 3000,
    batch_size: int = 512,
    lr: float = 1e-3,
    seed: int = 0,
) -> list[GaussianDynamicsNet]:
    """Decoders of ``model``'s shape (its input standardisation kept), each fitted from its
    own initialisation on its own bootstrap of the offline transitions ``[M, N]`` with the
    task encodings ``z = μ_m`` (``task_loc`` ``[M, z_dim]``, fixed): maximum likelihood of
    ``Δs``, Adam, ``steps`` minibatches of ``batch_size``. Seeded; the global stream is
    left as it was.
    """
    state, action, delta = model.transitions(data)
    inputs = (state, action, _per_task(task_loc, data), delta)
    inputs = [x.reshape(-1, x.shape[-1]).detach() for x in inputs]
    count = inputs[0].shape[0]
    fitted = []
    with torch.random.fork_rng(devices=[]):
        for member in range(members):
            torch.manual_seed(seed + member)
            net = copy.deepcopy(model.decoder)
            for layer in (net.hidden, net.out):
                layer.reset_parameters()
            sample = torch.randint(count, (count,), device=inputs[0].device)
            optimizer = torch.optim.Adam(net.parameters(), lr=lr)
            for _ in range(steps):
                batch = sample[torch.randint(count, (min(batch_size, count),))]
                s, a, z, d = (x[batch] for x in inputs)
                loss = -net.log_prob(s, a, z, d).mean()
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
            fitted.append(net.requires_grad_(False))
    return fitted


@torch.no_grad()
def disagreement(
    members: list[GaussianDynamicsNet], pairs: TensorDictBase, task_loc: torch.Tensor
) -> torch.Tensor:
    """``‖std_k loc_k(s, a, μ_m)‖₂`` over the members' predicted ``Δs`` means, ``[M, N]``."""
    z = _per_task(task_loc, pairs)
    locs = torch.stack([net(pairs["observation"], pairs["action"], z)[0] for net in members])
    return locs.std(0).norm(dim=-1)


@torch.no_grad()
def ensemble_nll(
    members: list[GaussianDynamicsNet], data: TensorDictBase, task_loc: torch.Tensor
) -> torch.Tensor:
    """Each member's mean ``−log p(Δs | s, a, μ_m)`` over the offline transitions ``[K]``
    (set beside the decoder's, it says whether the members fit the data as well)."""
    state, action, delta = BAMDPModel.transitions(data)
    z = _per_task(task_loc, data)
    return torch.stack([-net.log_prob(state, action, z, delta).mean() for net in members])


@torch.no_grad()
def error_signals(
    check: PenaltyCheck,
    model: BAMDPModel,
    task_loc: torch.Tensor,
    task_log_var: torch.Tensor,
    ensemble: list[GaussianDynamicsNet] | None = None,
    ratio: TensorDictModuleBase | None = None,
) -> dict[str, dict[str, torch.Tensor]]:
    """Each candidate signal at each place of ``check.pairs``: ``{signal: {place: [M, ·]}}``.

    ``u_hat`` is the check's own û (``check.u`` plus h̃_min); ``ensemble_disagreement`` needs
    ``ensemble`` and ``log_ratio`` needs ``ratio`` (ŵ, reading û's task inputs); either left
    ``None`` is left out.
    """
    signals: dict[str, dict[str, torch.Tensor]] = {name: {} for name in SIGNALS}
    for place in PLACES:
        pairs = check.pairs[place]
        signals["u_hat"][place] = check.u[place] + check.h_min
        signals["decoder_sigma"][place] = decoder_sigma(model, pairs, task_loc)
        if ensemble is not None:
            signals["ensemble_disagreement"][place] = disagreement(ensemble, pairs, task_loc)
        if ratio is not None:
            inputs = task_inputs(pairs["observation"], pairs["action"], task_loc, task_log_var)
            weight = ratio(inputs)[ratio.out_keys[0]].squeeze(-1)
            signals["log_ratio"][place] = weight.log()
    return {name: values for name, values in signals.items() if values}


def signal_summary(
    signals: dict[str, dict[str, torch.Tensor]], nll: dict[str, torch.Tensor]
) -> dict[str, float]:
    """JSON-ready, per signal, how well it sees the true error ``nll`` (``PenaltyCheck.nll``)
    at the simulated pairs: ``spearman`` (its rank correlation with the NLL), ``auroc`` (how
    well it picks out the pairs whose NLL is above the offline data's 99th percentile; 0.5 is
    chance, NaN with no such pair) and ``rise`` (its simulated mean above its offline mean,
    in offline standard deviations; ``nll/rise`` is the same for the NLL itself).

    Example:
        >>> nll = {"offline": torch.arange(100.0), "simulated": torch.tensor([5.0, 500.0])}
        >>> s = signal_summary({"x": {"offline": torch.arange(100.0),
        ...                           "simulated": torch.tensor([1.0, 2.0])}}, nll)
        >>> round(s["x/spearman"], 6), s["x/auroc"], round(s["x/rise"], 2)
        (1.0, 1.0, -1.65)
    """
    simulated = nll["simulated"].flatten().float()
    off_data = simulated > torch.quantile(nll["offline"].flatten().float(), 0.99)

    def rise(values: dict[str, torch.Tensor]) -> float:
        offline = values["offline"].flatten().float()
        return float((values["simulated"].float().mean() - offline.mean()) / offline.std())

    out = {"nll/rise": rise(nll)}
    for name, values in signals.items():
        signal = values["simulated"].flatten().float()
        out[f"{name}/spearman"] = spearman(signal, simulated)
        out[f"{name}/auroc"] = auroc(signal, off_data)
        out[f"{name}/rise"] = rise(values)
    return out
