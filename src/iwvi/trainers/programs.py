"""Runs as plain lists of phases: two-stage (Algorithm 1), joint (Algorithms 2 and 3) and
policy evaluation (Sect. V-A).

Example:
    >>> from iwvi.config import JointConfig, RunConfig
    >>> cfg = RunConfig(joint=JointConfig(outer_iterations=2, iw_iterations=2))
    >>> [phase.name for phase in joint(cfg)]  # doctest: +NORMALIZE_WHITESPACE
    ['bounds', 'it1/vae', 'it1/penalty', 'it1/planning', 'it1/evaluation',
     'it2/iw0/ratio', 'it2/iw0/vae', 'it2/iw1/ratio', 'it2/iw1/vae',
     'it2/penalty', 'it2/planning', 'it2/evaluation']
"""

from __future__ import annotations

from iwvi.config import RunConfig
from iwvi.trainers.phases import (
    Bounds,
    Evaluate,
    FitModel,
    FitPenaltyAndPrior,
    FitRatio,
    Phase,
    Plan,
)

__all__ = ["PROGRAMS", "joint", "policy_evaluation", "two_stage"]


def bounds(config: RunConfig) -> list[Phase]:
    """The reference-bounds phase, when any bound is asked for."""
    return [Bounds("bounds", 0)] if config.bounds.random or config.bounds.oracle else []


def plan_and_evaluate(iteration: int) -> list[Phase]:
    """β⁰, û and κ̃ of the current model, then SAC in it, then the real-BAMDP return."""
    return [
        FitPenaltyAndPrior(f"it{iteration}/penalty", iteration),
        Plan(f"it{iteration}/planning", iteration),
        Evaluate(f"it{iteration}/evaluation", iteration),
    ]


def importance_weighted_rounds(
    config: RunConfig, iteration: int, fit_prior: bool = False
) -> list[Phase]:
    """Algorithm 3: ``iw_iterations`` × [κ̃ → simulated data → ŵ, weighted VAE], and with
    ``joint.final_ratio_refit`` one more ŵ fit for the final model (``it<k>/iw<n>/ratio``)."""
    phases: list[Phase] = []
    rounds = config.joint.iw_iterations
    for j in range(rounds):
        phases.append(FitRatio(f"it{iteration}/iw{j}/ratio", iteration))
        phases.append(
            FitModel(f"it{iteration}/iw{j}/vae", iteration, weighted=True, fit_prior=fit_prior)
        )
    if config.joint.final_ratio_refit:
        phases.append(FitRatio(f"it{iteration}/iw{rounds}/ratio", iteration))
    return phases


def two_stage(config: RunConfig) -> list[Phase]:
    """Algorithm 1: plain VAE, penalty and prior, planning, evaluation."""
    return [*bounds(config), FitModel("it1/vae", 1), *plan_and_evaluate(1)]


def joint(config: RunConfig) -> list[Phase]:
    """Algorithm 2: iteration 1 is two-stage; each later one runs Algorithm 3, then
    re-plans in the weighted model (``config.joint.outer_iterations`` in all)."""
    phases = two_stage(config)
    for iteration in range(2, config.joint.outer_iterations + 1):
        phases += importance_weighted_rounds(config, iteration)
        phases += plan_and_evaluate(iteration)
    return phases


def policy_evaluation(config: RunConfig) -> list[Phase]:
    """Sect. V-A: the model fitted for a fixed target policy: plain VAE, then Algorithm 3
    with the target policy's occupancy (no penalty, planning or evaluation phases); each model
    fit also fits β⁰, which the simulated occupancy's belief starts from."""
    phases = [*bounds(config), FitModel("it1/vae", 1, fit_prior=True)]
    for iteration in range(2, config.joint.outer_iterations + 1):
        phases += importance_weighted_rounds(config, iteration, fit_prior=True)
    return phases


PROGRAMS = {"two_stage": two_stage, "joint": joint, "policy_evaluation": policy_evaluation}
"""The phase lists by name."""
