"""The run: state, phases, phase lists (two-stage, joint, policy evaluation) and the trainer.

Example:
    >>> from iwvi.trainers import programs
    >>> from iwvi.config import RunConfig
    >>> [phase.name for phase in programs.two_stage(RunConfig())]
    ['bounds', 'it1/vae', 'it1/penalty', 'it1/planning', 'it1/evaluation']
"""

from iwvi.trainers import programs
from iwvi.trainers.context import (
    POLICY_OBS_KEYS,
    RunContext,
    make_model,
    make_penalty,
    make_ratio,
    make_run_state,
)
from iwvi.trainers.fitting import EarlyStoppedFitter, FitConfig, FitResult
from iwvi.trainers.loading import load_run, load_run_config
from iwvi.trainers.model_fit import fit_vae
from iwvi.trainers.prior_fit import VampPriorLoss, fit_belief_prior, fit_vamp_prior
from iwvi.trainers.state import BeliefPrior, RunState
from iwvi.trainers.trainer import HOOK_POINTS, Trainer, phase_seed

__all__ = [
    "HOOK_POINTS",
    "POLICY_OBS_KEYS",
    "BeliefPrior",
    "EarlyStoppedFitter",
    "FitConfig",
    "FitResult",
    "RunContext",
    "RunState",
    "Trainer",
    "VampPriorLoss",
    "fit_belief_prior",
    "fit_vae",
    "fit_vamp_prior",
    "load_run",
    "load_run_config",
    "make_model",
    "make_penalty",
    "make_ratio",
    "make_run_state",
    "phase_seed",
    "programs",
]
