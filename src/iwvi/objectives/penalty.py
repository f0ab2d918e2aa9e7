"""The penalty regression, h̃_min, the per-transition model loss and κ̃ (eq. 13;
docs/concepts.md, "The penalty")."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from iwvi.models.bamdp import BAMDPModel
from iwvi.models.conditioned import PenaltyModel
from iwvi.objectives.elbo import gaussian_kl_to_standard

__all__ = ["LOSS_WEIGHTINGS", "PenaltyLoss", "kappa", "min_nll", "model_nll", "transition_nll"]

LOSS_WEIGHTINGS = ("per_task", "joint", "unnormalised")
"""How importance weights enter ℓ̃ (:func:`model_nll`)."""


def transition_nll(model: BAMDPModel, data: TensorDictBase, z: torch.Tensor) -> torch.Tensor:
    """``−log P̂(Δs | s, a, z)`` per transition ``[M, N]`` for a ``z`` ``[M, z_dim]`` per task."""
    state, action, delta = model.transitions(data)
    z = z.unsqueeze(-2).expand(*state.shape[:-1], -1)
    return -model.decoder.log_prob(state, action, z, delta)


@torch.no_grad()
def min_nll(model: BAMDPModel, data: TensorDictBase, task_loc: torch.Tensor) -> torch.Tensor:
    """h̃_min = min over (m, n) of ``−log P̂(Δs_{m,n} | s, a, z = μ_m)`` (eq. 13).

    Example:
        >>> from iwvi.data import collect_offline_dataset
        >>> from iwvi.tasks import ViscousPendulum
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=3, num_transitions=5)
        >>> model = BAMDPModel(2, 1)
        >>> h = min_nll(model, data, torch.zeros(3, 1))
        >>> bool(h <= transition_nll(model, data, torch.zeros(3, 1)).mean())
        True
    """
    return transition_nll(model, data, task_loc).min()


@torch.no_grad()
def model_nll(
    model: BAMDPModel,
    data: TensorDictBase,
    task_loc: torch.Tensor,
    task_log_var: torch.Tensor,
    weight: torch.Tensor | None = None,
    num_samples: int = 16,
    seed: int = 0,
    kl_weight: float = 0.0,
    weighting: str = "per_task",
) -> torch.Tensor:
    """ℓ̃: the per-transition model loss ``E_{z~q_m}[(1/M) Σ_m Σ_n w ℓ / Σ_n w]`` (eqs. 6, 13),
    with ``ℓ_{m,n} = −log P̂(Δs_{m,n} | s, a, z) + kl_weight · KL(q_m ‖ N(0, I))``.

    ``weight`` ``[M, N]`` is the importance weight (``ŵ``, α = 1, in the joint iterations).
    ``weighting="per_task"`` (eq. 6) self-normalises it within each task, so every task counts
    1/M (a task whose weights are all 0 is left out) and ℓ̃ is a weighted mean of
    per-transition losses, never below h̃_min (an estimated ŵ need not average to 1 on the
    offline data); ``"joint"`` self-normalises it over all
    ``(m, n)`` at once (each task then counts by its Σₙŵ); ``"unnormalised"`` takes the plain
    mean of ``w · ℓ`` (the authors' code; it can fall below h̃_min). Unweighted, all three
    are the plain mean. The expectation over ``z`` uses ``num_samples`` draws from a seeded
    generator. ``kl_weight = 0`` (the default) leaves the KL out; ``ν / N`` spreads each
    task's ``ν·KL`` of the (sum-form) ELBO over its ``N`` transitions (the authors' ℓ̃);
    ``ν`` puts it on every transition (the paper's ``L``, eq. 6).

    Example:
        >>> from iwvi.data import collect_offline_dataset
        >>> from iwvi.tasks import ViscousPendulum
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=2, num_transitions=4)
        >>> model, loc, log_var = BAMDPModel(2, 1), torch.ones(2, 1), torch.zeros(2, 1)
        >>> gap = model_nll(model, data, loc, log_var, kl_weight=0.25) - model_nll(
        ...     model, data, loc, log_var)
        >>> round(float(gap), 4)  # KL(N(1, 1) ‖ N(0, 1)) / N, N = 4
        0.125
    """
    if kl_weight < 0:
        raise ValueError(f"kl_weight={kl_weight}; expected >= 0")
    if weighting not in LOSS_WEIGHTINGS:
        raise ValueError(f"weighting={weighting!r}; expected one of {LOSS_WEIGHTINGS}")
    generator = torch.Generator(device=task_loc.device).manual_seed(seed)
    total = torch.zeros((), device=task_loc.device)
    kl = None
    if kl_weight != 0.0:
        kl = kl_weight * gaussian_kl_to_standard(task_loc, task_log_var).unsqueeze(-1)  # [M, 1]
    for _ in range(num_samples):
        noise = torch.randn(task_loc.shape, generator=generator, device=task_loc.device)
        nll = transition_nll(model, data, task_loc + noise * (0.5 * task_log_var).exp())
        if kl is not None:
            nll = nll + kl
        total = total + _weighted_mean(nll, weight, weighting)
    return total / num_samples


def _weighted_mean(loss: torch.Tensor, weight: torch.Tensor | None, weighting: str) -> torch.Tensor:
    """The mean of ``loss`` ``[M, N]`` under ``weight`` as :func:`model_nll` describes."""
    if weight is None:
        return loss.mean()
    if weighting == "per_task":  # a task with no weight at all has no weighted mean: left out
        total = weight.sum(-1)
        weighted = (loss * weight).sum(-1) / total.clamp_min(torch.finfo(total.dtype).tiny)
        return weighted[total > 0].mean()
    if weighting == "joint":
        return (loss * weight).sum() / weight.sum()
    return (loss * weight).mean()


def kappa(
    loss: float | torch.Tensor, h_min: float | torch.Tensor, c: float = 0.1, gamma: float = 0.99
):
    """κ̃ = c (1 − γ) / (2 √(ℓ̃ − h̃_min)) (eq. 13).

    Example:
        >>> round(kappa(loss=3.0, h_min=-1.0, c=0.1, gamma=0.99), 8)
        0.00025
    """
    if c < 0:
        raise ValueError(f"c={c}; expected >= 0")
    if not 0 <= gamma < 1:
        raise ValueError(f"gamma={gamma}; expected 0 <= gamma < 1")
    gap = float(loss) - float(h_min)
    if not gap > 0:
        raise ValueError(
            f"kappa: the model loss {float(loss):.6g} is not above h_min {float(h_min):.6g}; "
            "κ̃ needs ℓ̃ > h̃_min"
        )
    return c * (1.0 - gamma) / (2.0 * math.sqrt(gap))


class PenaltyLoss(LossModule):
    """MSE of û(s, a, z, μ_m, log σ²_m) against ``−log P̂(Δs | s, a, z)``, ``z ~ q_m``
    (eq. 13; docs/concepts.md, "The penalty").

    The decoder is frozen (no gradient reaches it). The input is an ``[M, N]`` dataset
    carrying ``task_loc``/``task_log_var`` ``[M, N, z_dim]`` (the tasks' encodings); one
    ``z`` per task is drawn at each call.

    Example:
        >>> from iwvi.data import collect_offline_dataset
        >>> from iwvi.tasks import ViscousPendulum
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=3, num_transitions=5)
        >>> data["task_loc"] = data["task_log_var"] = torch.zeros(3, 5, 1)
        >>> loss = PenaltyLoss(PenaltyModel(2, 1, 1), BAMDPModel(2, 1))
        >>> loss(data)["loss_penalty"].shape
        torch.Size([])
    """

    def __init__(self, penalty: PenaltyModel, model: BAMDPModel) -> None:
        super().__init__()
        self.penalty = penalty
        self.model = model

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        loc, log_var = tensordict["task_loc"][:, 0], tensordict["task_log_var"][:, 0]
        z = loc + torch.randn_like(loc) * (0.5 * log_var).exp()
        with torch.no_grad():
            target = transition_nll(self.model, tensordict, z)
        inputs = tensordict.select("observation", "action", "task_loc", "task_log_var")
        inputs["z"] = z.unsqueeze(-2).expand_as(tensordict["task_loc"])
        prediction = self.penalty(inputs)[self.penalty.out_keys[0]].squeeze(-1)
        return TensorDict(loss_penalty=(prediction - target).square().mean())
