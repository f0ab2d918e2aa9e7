"""Model-side phases: the (importance-weighted) VAE fit and the density-ratio fit."""

from __future__ import annotations

import dataclasses
import zlib
from dataclasses import dataclass
from typing import ClassVar

import torch
from tensordict import TensorDict

from iwvi.envs.occupancy import collect_simulated_occupancy
from iwvi.objectives.ratio import DensityRatioLoss
from iwvi.trainers.context import RunContext
from iwvi.trainers.fitting import EarlyStoppedFitter
from iwvi.trainers.model_fit import fit_members, fit_vae
from iwvi.trainers.phases.base import (
    Phase,
    encode_tasks,
    fit_prior,
    ratio_inputs,
    ratio_on_offline,
    record_fit,
    update_kappa,
)
from iwvi.trainers.state import RunState

__all__ = ["FitModel", "FitRatio"]


@dataclass(frozen=True)
class FitModel(Phase):
    """Fits the BAMDP model by the ELBO (eq. 3), or by eq. (14) with ``weighted=True``.

    Reads ``data`` (and ``ratio``, ``task_loc`` when weighted: ŵ^α on the offline
    transitions, frozen); writes ``model``, ``task_loc``, ``task_log_var``, ``h_min`` (and
    ``prior`` with ``fit_prior``). An ensemble's members are then refitted on their
    bootstraps (with the same weights), with the new encodings: ``model.ensemble_steps``
    from their initialisation the first time, ``model.ensemble_refit_steps`` after.
    The weighted fit warm-starts from the current model.

    Example:
        >>> FitModel("it2/iw0/vae", iteration=2, weighted=True).hook
        'post_model_fit'
    """

    weighted: bool = False
    """fit with the importance weights of the last ratio fit (eq. 14)"""
    fit_prior: bool = False
    """then fit β⁰ of the new encodings (the policy-evaluation program, which has no
    penalty-and-prior phase; a VampPrior's fit is recorded as ``<name>/prior``)"""
    hook: ClassVar[str] = "post_model_fit"

    def run(self, state: RunState, context: RunContext) -> RunState:
        config = context.config
        train, valid = state.train_data, state.valid_data
        fit = config.vae_fit
        if self.weighted:
            fit = dataclasses.replace(fit, keep=config.joint.iw_vae_keep or fit.keep)
            weight = ratio_on_offline(state).pow(config.joint.alpha)
            nv = state.num_validation
            train = train.clone(False).set("weight", weight[nv:])
            valid = valid.clone(False).set("weight", weight[:nv])
        result = fit_vae(
            state.model,
            train,
            valid,
            fit,
            config.joint.kl_weight,
            logger=context.logger,
            progress=config.progress,
            name=self.name,
        )
        record_fit(state, self.name, result)
        encode_tasks(state, config.penalty.h_min_z, config.seed)
        if state.model.members is not None:
            first = not any("members" in record for record in state.results["phases"].values())
            steps = config.model.ensemble_steps if first else config.model.ensemble_refit_steps
            seed = config.seed + zlib.crc32(self.name.encode())
            nv = state.num_validation
            fit = fit_members(
                state.model, train, state.task_loc[nv:], steps, seed, lr=config.model.ensemble_lr
            )
            state.phase_record(self.name)["members"] = {**fit, "steps": steps}
            context.log_scalar(f"{self.name}/members_nll", fit["nll_after"], state.completed)
        if self.fit_prior:
            fit_prior(state, context, f"{self.name}/prior")
        return state


@dataclass(frozen=True)
class FitRatio(Phase):
    """One density-ratio round of Algorithm 3: κ̃, simulated occupancy, ŵ.

    Reads ``model``, ``task_loc``, ``task_log_var``, ``ratio_weight`` (for κ̃), the policy
    (planned, or the target policy); writes ``kappa``, ``ratio``, ``ratio_weight``,
    ``last_simulated``. The occupancy data are rollouts of the current stochastic policy
    with ``z = μ_m`` and no penalty (Algorithm 3, eq. 14); κ̃ is logged as ``<round>/kappa``.

    Example:
        >>> FitRatio("it2/iw0/ratio", iteration=2).round_name
        'it2/iw0'
    """

    hook: ClassVar[str] = "post_ratio_fit"

    @property
    def round_name(self) -> str:
        """The name of the round (the phase name without ``/ratio``)."""
        return self.name.removesuffix("/ratio")

    def run(self, state: RunState, context: RunContext) -> RunState:
        config = context.config
        update_kappa(state, context, f"{self.round_name}/kappa")
        simulated = collect_simulated_occupancy(
            context.learned_bamdp(state),
            context.policy(state),
            num_transitions=config.data.num_transitions,
            gamma=config.gamma,
            oversample=config.ratio.oversample,
            seed=int(torch.randint(2**31 - 1, ())),
            scheme=config.ratio.occupancy_scheme,
            envs_per_task=config.ratio.occupancy_envs,
            first_start=config.ratio.first_start,
        )
        pairs = TensorDict(
            offline=ratio_inputs(state, state.data),
            simulated=simulated.select("observation", "action", "z", "task_loc"),
            batch_size=state.data.batch_size[:1],
        )
        net = state.ratio.net
        if not net.input_norm_fitted:
            net.fit_input_norm(torch.cat([pairs["offline", k] for k in state.ratio.in_keys], -1))
        nv = state.num_validation
        fitter = EarlyStoppedFitter(
            state.ratio,
            DensityRatioLoss(state.ratio),
            config.ratio.fit,
            name=self.name,
            logger=context.logger,
            progress=config.progress,
        )
        record_fit(state, self.name, fitter.fit(pairs[nv:], pairs[:nv]))
        state.ratio_weight = ratio_on_offline(state)
        state.ratio_fits += 1
        state.last_simulated = simulated
        return state
