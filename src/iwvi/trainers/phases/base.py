"""The phase protocol and the small steps that several phases share."""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import ClassVar

import torch
from tensordict import TensorDict, TensorDictBase

from iwvi.objectives.penalty import kappa, min_nll, model_nll
from iwvi.trainers.context import RunContext
from iwvi.trainers.fitting import FitResult
from iwvi.trainers.prior_fit import fit_belief_prior
from iwvi.trainers.state import RunState

__all__ = [
    "Phase",
    "encode_tasks",
    "fit_prior",
    "ratio_inputs",
    "ratio_on_offline",
    "record_fit",
    "update_kappa",
]


@dataclass(frozen=True)
class Phase(abc.ABC):
    """One checkpointed step of a run: ``state = phase.run(state, context)``.

    A phase reads and writes only :class:`~iwvi.trainers.RunState` fields (each subclass's
    docstring lists them) and records into ``state.results``. After it, the trainer fires the
    phase's :attr:`hook` point, then checkpoints.

    Example:
        >>> from dataclasses import dataclass
        >>> @dataclass(frozen=True)
        ... class CountTasks(Phase):
        ...     hook: ClassVar[str] = "post_phase"
        ...     def run(self, state, context):
        ...         state.results["num_tasks"] = state.data.batch_size[0]
        ...         return state
        >>> CountTasks("count", iteration=1).name
        'count'
    """

    name: str
    """unique name, also the prefix of its logged scalars (e.g. ``it2/iw3/ratio``)"""
    iteration: int
    """outer iteration (1-based); 0 for the bounds"""
    hook: ClassVar[str] = "post_phase"
    """the hook point fired after this kind of phase (besides ``post_phase``)"""

    @abc.abstractmethod
    def run(self, state: RunState, context: RunContext) -> RunState:
        """Does the phase's work on ``state`` and returns it."""


def record_fit(state: RunState, name: str, result: FitResult) -> None:
    """Writes an early-stopped fit's summary and learning curve into ``state.results``."""
    state.phase_record(name).update(
        best_epoch=result.best_epoch,
        kept_epoch=result.kept_epoch,
        kept_valid_loss=result.kept_valid_loss,
        epochs=result.epochs,
        best_valid_loss=result.best_valid_loss,
        initial_valid_loss=result.initial_valid_loss,
        fit_seconds=round(result.seconds, 2),
    )
    state.results.setdefault("curves", {})[name] = result.history


def fit_prior(state: RunState, context: RunContext, record_name: str) -> None:
    """β⁰ of the current encodings into ``state.prior`` (a VampPrior's fit recorded as
    ``record_name``): the one place a belief's prior is fitted."""
    config = context.config
    prior, prior_fit = fit_belief_prior(
        state.model,
        state.data,
        state.task_loc,
        state.task_log_var,
        config.belief,
        state.num_validation,
        config.seed,
    )
    if prior_fit is not None:
        record_fit(state, record_name, prior_fit)
    state.prior = prior


@torch.no_grad()
def encode_tasks(state: RunState, h_min_z: str = "mean", seed: int = 0) -> None:
    """Writes ``task_loc``, ``task_log_var`` (q(z|D_m) of every task) and ``h_min``, with
    ``z = μ_m`` (``h_min_z="mean"``, eq. 13) or one ``z ~ q_m`` per task drawn from ``seed``
    (``"sample"``, the authors' code)."""
    state.task_loc, state.task_log_var = state.model.encode(state.data)
    z = state.task_loc
    if h_min_z == "sample":
        generator = torch.Generator(device=z.device).manual_seed(seed)
        noise = torch.randn(z.shape, generator=generator, device=z.device)
        z = z + noise * (0.5 * state.task_log_var).exp()
    state.h_min = float(min_nll(state.model, state.data, z))


def update_kappa(state: RunState, context: RunContext, name: str) -> None:
    """Writes κ̃ from the (importance-weighted, α = 1) per-transition model loss ℓ̃ and h̃_min;
    ``penalty.model_loss_kl`` says how much of KL(q_m ‖ p) ℓ̃ carries per transition."""
    config = context.config
    nu, num_transitions = config.joint.kl_weight, state.data.batch_size[1]
    kl_weight = {"none": 0.0, "kl_over_n": nu / num_transitions, "kl": nu}
    loss = model_nll(
        state.model,
        state.data,
        state.task_loc,
        state.task_log_var,
        weight=state.ratio_weight,
        kl_weight=kl_weight[config.penalty.model_loss_kl],
        weighting=config.penalty.model_loss_weighting,
    )
    try:
        state.kappa = kappa(loss, state.h_min, config.penalty.c, config.gamma)
    except ValueError as err:
        if config.penalty.model_loss_weighting != "unnormalised" or state.ratio_weight is None:
            raise
        raise ValueError(
            f"{name}: {err} with penalty.model_loss_weighting='unnormalised' (the authors' ℓ̃, "
            "the mean of ŵ·ℓ, falls below h̃_min when ŵ averages well below 1 on the offline "
            "data; their code then takes the square root of a negative number); expected "
            "'per_task' or 'joint', which are weighted means and stay above h̃_min"
        ) from None
    context.log_scalar(name, state.kappa, state.completed)
    context.log_scalar(f"{name}_model_loss", float(loss), state.completed)
    context.log_scalar(f"{name}_h_min", state.h_min, state.completed)


def ratio_inputs(state: RunState, data: TensorDictBase) -> TensorDict:
    """ŵ's inputs on ``[M, N]`` transitions of the run's tasks: ``z = μ_m``."""
    loc = state.task_loc.unsqueeze(1).expand(*data.batch_size, -1)
    return TensorDict(
        observation=data["observation"],
        action=data["action"],
        z=loc,
        task_loc=loc,
        batch_size=data.batch_size,
    )


@torch.no_grad()
def ratio_on_offline(state: RunState) -> torch.Tensor:
    """ŵ(s, a, z = μ_m, μ_m) on every offline transition ``[M, N]``."""
    out = state.ratio(ratio_inputs(state, state.data))
    return out[state.ratio.out_keys[0]].squeeze(-1)
