"""Fitting the VampPrior β⁰_K to the aggregate posterior of the encoded tasks."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

from iwvi.config import VAMP_FIT, BeliefConfig, FitConfig
from iwvi.models.bamdp import BAMDPModel, aggregate_posterior_gaussian
from iwvi.models.encoder import SetEncoderNet
from iwvi.models.prior import GaussianMixture, VampPrior
from iwvi.trainers.fitting import EarlyStoppedFitter, FitResult
from iwvi.trainers.state import BeliefPrior

__all__ = ["VAMP_FIT", "VampPriorLoss", "fit_belief_prior", "fit_vamp_prior"]


class VampPriorLoss:
    """``-mean log β⁰_K(z)`` over ``z ~ q(z|D_m)`` (``samples`` per task) of a batch of tasks.

    A sample estimate of the cross-entropy of the aggregate posterior of the batch to β⁰_K,
    i.e. of ``KL(aggregate ‖ β⁰_K)`` up to the aggregate's entropy, which does not depend on
    the pseudo-inputs. The batch holds the encodings ``"loc"``, ``"log_var"`` ``[tasks, d]``.

    Example:
        >>> from iwvi.models import SetEncoderNet
        >>> prior = VampPrior(SetEncoderNet(2, 1, 1), torch.randn(3, 5, 5), state_dim=2)
        >>> batch = TensorDict(loc=torch.zeros(4, 1), log_var=torch.zeros(4, 1), batch_size=[4])
        >>> VampPriorLoss(prior)(batch)["loss_nll"].shape
        torch.Size([])
    """

    def __init__(self, prior: VampPrior, samples: int = 8) -> None:
        if samples < 1:
            raise ValueError(f"samples={samples}; expected an integer >= 1")
        self.prior, self.samples = prior, samples

    def __call__(self, batch: TensorDictBase) -> TensorDict:
        loc, log_var = batch["loc"], batch["log_var"]
        noise = torch.randn(self.samples, *loc.shape, device=loc.device, dtype=loc.dtype)
        z = loc + torch.exp(0.5 * log_var) * noise
        return TensorDict(loss_nll=-self.prior(z).mean())


def fit_vamp_prior(
    encoder: SetEncoderNet,
    data: TensorDictBase,
    task_loc: torch.Tensor,
    task_log_var: torch.Tensor,
    num_components: int = 16,
    set_size: int | None = None,
    num_validation: int | None = None,
    config: FitConfig | None = None,
    samples: int = 8,
    seed: int = 0,
) -> tuple[GaussianMixture, FitResult]:
    """Fits ``K = num_components`` pseudo-input sets to the encodings of an ``[M, N]`` dataset.

    The pseudo-inputs start as random subsets of ``set_size`` transitions (default ``N``, the
    set size the encoder was trained on) of training tasks spread over the encodings
    (:meth:`~iwvi.models.VampPrior.from_data`), and Adam minimises
    :class:`VampPriorLoss` on the encodings ``(task_loc, task_log_var) [M, d]`` of the tasks
    ``num_validation..M-1`` (default: the last 80%), early-stopped by
    :class:`~iwvi.trainers.EarlyStoppedFitter` on the held-out tasks ``0..num_validation-1``
    (defaults: :data:`VAMP_FIT`). The encoder is frozen and left as it was; the global RNG
    is untouched (the fit draws from ``seed``). Returns the fitted β⁰_K as a
    :class:`~iwvi.models.GaussianMixture` and the fit's record.

    Example:
        >>> from iwvi.data import collect_offline_dataset
        >>> from iwvi.models import BAMDPModel
        >>> from iwvi.tasks import ViscousPendulum
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=10, num_transitions=20)
        >>> model = BAMDPModel(2, 1)
        >>> loc, log_var = model.encode(data)
        >>> fit = FitConfig(lr=1e-2, patience=2, max_epochs=5, tasks_per_step=None)
        >>> mix, result = fit_vamp_prior(model.encoder, data, loc.detach(), log_var.detach(),
        ...                              num_components=4, config=fit)
        >>> mix.num_components, result.epochs <= 5
        (4, True)
    """
    num_tasks = task_loc.shape[0]
    nv = max(1, num_tasks // 5) if num_validation is None else num_validation
    if not 1 <= nv < num_tasks:
        raise ValueError(f"num_validation={nv}; expected in [1, {num_tasks})")
    encodings = TensorDict(
        loc=task_loc.detach(), log_var=task_log_var.detach(), batch_size=[num_tasks]
    )
    devices = [task_loc.device] if task_loc.is_cuda else []
    trainable = [p.requires_grad for p in encoder.parameters()]
    encoder.requires_grad_(False)
    try:
        with torch.random.fork_rng(devices=devices):
            torch.manual_seed(seed)
            generator = torch.Generator().manual_seed(seed)
            prior = VampPrior.from_data(
                encoder, data[nv:], num_components, set_size, generator, task_loc[nv:]
            )
            fitter = EarlyStoppedFitter(
                prior, VampPriorLoss(prior, samples), config or VAMP_FIT, "prior", progress=False
            )
            result = fitter.fit(encodings[nv:], encodings[:nv], valid_seed=seed)
    finally:
        for param, flag in zip(encoder.parameters(), trainable, strict=True):
            param.requires_grad_(flag)
    return prior.mixture(), result


def fit_belief_prior(
    model: BAMDPModel,
    data: TensorDictBase,
    task_loc: torch.Tensor,
    task_log_var: torch.Tensor,
    config: BeliefConfig,
    num_validation: int,
    seed: int = 0,
) -> tuple[BeliefPrior, FitResult | None]:
    """β⁰ of the current encodings ``(task_loc, task_log_var)``.

    With ``config.prior == "gaussian"``: the single-Gaussian (moment-matched) fit of the
    aggregate posterior, and no fit record. With ``"vamp"``: the VampPrior of
    :func:`fit_vamp_prior` with its moment-matched Gaussian, and its fit record.

    Example:
        >>> from iwvi.config import BeliefConfig
        >>> loc, log_var = torch.tensor([[0.0], [2.0]]), torch.zeros(2, 1)
        >>> prior, record = fit_belief_prior(None, None, loc, log_var, BeliefConfig(), 1)
        >>> prior.loc, record
        (tensor([1.]), None)
    """
    if config.prior == "gaussian":
        return BeliefPrior(*aggregate_posterior_gaussian(task_loc, task_log_var)), None
    mixture, result = fit_vamp_prior(
        model.encoder,
        data,
        task_loc,
        task_log_var,
        num_components=config.pseudo_inputs,
        set_size=config.pseudo_input_size,
        num_validation=num_validation,
        config=config.prior_fit,
        seed=seed,
    )
    return BeliefPrior(*mixture.moments(), mixture), result
