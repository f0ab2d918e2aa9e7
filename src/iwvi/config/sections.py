"""The sections of a run's config: data, belief, penalty, ratio, MM loop, objective,
evaluation, bounds, logger and the policy-evaluation experiment's prediction settings."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from iwvi.config.fit import VAMP_FIT, FitConfig
from iwvi.utils.checks import check_field
from iwvi.utils.checks import require as _require

__all__ = [
    "JOINT_STOPS",
    "MM_TESTS",
    "PENALTY_SIGNALS",
    "BeliefConfig",
    "BoundsConfig",
    "DataConfig",
    "EvalConfig",
    "JointConfig",
    "LoggerConfig",
    "ObjectiveConfig",
    "PenaltyConfig",
    "PredictionConfig",
    "RatioConfig",
]

JOINT_STOPS = ("kept", "never")
"""``joint.stop``: when Algorithm 2 ends before ``outer_iterations``."""

PENALTY_SIGNALS = ("u_hat", "disagreement", "max_std")
"""``penalty.signal``: the model-error signal the penalty and the cut-off read."""

MM_TESTS = ("iteration", "policy")
"""``objective.mm_test``: what the MM step between outer iterations compares."""


@dataclass
class DataConfig:
    """Offline data (the paper's Sect. V)."""

    num_tasks: int = 100
    """M: tasks in the offline data"""
    num_transitions: int = 200
    """N: transitions per task (one episode of the behaviour policy)"""
    num_validation: int = 20
    """tasks 0..num_validation-1 validate every fit; the rest train"""
    path: str | None = None
    """load this saved dataset instead of collecting one"""
    action_scale: float = 1.0
    """the uniform random behaviour policy acts in this fraction of the action range (around
    its centre): below 1, the data rarely visit the states that need large actions"""
    initial_low: list[float] | None = None
    """with ``initial_high``: the offline episodes start uniformly in the box
    ``[initial_low, initial_high]`` (one bound per state dimension) instead of from the
    family's initial law, which the simulated and the real BAMDP keep; None: the family's law"""
    initial_high: list[float] | None = None
    """upper corner of that box (given together with ``initial_low``)"""

    def __post_init__(self) -> None:
        check_field(self, "num_tasks", self.num_tasks >= 2, ">= 2")
        check_field(self, "action_scale", 0 < self.action_scale <= 1, "in (0, 1]")
        low, high = self.initial_low, self.initial_high
        check_field(
            self,
            "initial_high",
            (low is None) == (high is None),
            f"given together with initial_low (initial_low={low})",
        )
        if low is not None:
            check_field(
                self,
                "initial_high",
                len(high) == len(low) and all(h >= lo for lo, h in zip(low, high, strict=False)),
                f"as many bounds as initial_low={list(low)}, each >= its lower bound",
            )
        check_field(self, "num_transitions", self.num_transitions >= 1, ">= 1")
        check_field(
            self,
            "num_validation",
            1 <= self.num_validation < self.num_tasks,
            f"in [1, num_tasks={self.num_tasks})",
        )


@dataclass
class BeliefConfig:
    """The online belief updater (docs/concepts.md, "Belief updates")."""

    kind: str = "grid"
    """grid (exact posterior on a grid, then a Gaussian fit), filter (one Gaussian
    filter/Laplace step per transition), variational (the faithful update, warm-started) or
    any kind added with iwvi.models.belief.register_belief"""
    grid_size: int | None = None
    """grid points per latent dimension; None: 64 for z_dim 1, 16 for z_dim 2, 8 for z_dim 3"""
    grid_span: float = 4.0
    """the grid covers prior_loc ± grid_span · prior_std"""
    iterations: int = 2
    """optimiser steps per transition (variational and filter beliefs)"""
    prior: str = "gaussian"
    """β⁰: gaussian (the Gaussian fit of the aggregate posterior) or vamp (a VampPrior of
    pseudo_inputs components; the grid belief uses the mixture, the others its moment-matched
    Gaussian)"""
    pseudo_inputs: int = 16
    """K: pseudo-input sets of the VampPrior"""
    pseudo_input_size: int | None = None
    """transitions per pseudo-input set; None: N, the offline tasks' set size"""
    prior_fit: FitConfig = field(default_factory=lambda: dataclasses.replace(VAMP_FIT))
    """optimisation of the pseudo-inputs (full-batch Adam, early-stopped on validation tasks)"""

    def __post_init__(self) -> None:
        priors = ("gaussian", "vamp")
        _require(self.prior in priors, "belief.prior", self.prior, f"one of {priors}")
        _require(self.pseudo_inputs >= 1, "belief.pseudo_inputs", self.pseudo_inputs, ">= 1")
        if self.pseudo_input_size is not None:
            _require(
                self.pseudo_input_size >= 1,
                "belief.pseudo_input_size",
                self.pseudo_input_size,
                ">= 1 or None",
            )
        if self.grid_size is not None:
            _require(self.grid_size >= 2, "belief.grid_size", self.grid_size, ">= 2 or None")
        _require(self.grid_span > 0, "belief.grid_span", self.grid_span, "> 0")
        _require(self.iterations >= 1, "belief.iterations", self.iterations, ">= 1")


@dataclass
class PenaltyConfig:
    """Penalty model û and κ̃ (eq. 13; docs/concepts.md, "The penalty")."""

    c: float = 0.1
    """c of κ̃ = c(1−γ) / (2√(ℓ̃ − h̃_min))"""
    hidden: tuple[int, ...] = (16, 16, 16)
    """hidden widths of û (tanh)"""
    divergence_reward: float = -200.0
    """reward of a simulated step that leaves 2× the offline state range (and ends it)"""
    state_bound_factor: float = 2.0
    """simulated states are bounded by this factor × the largest offline |s|"""
    fit: FitConfig = field(default_factory=FitConfig)
    """optimisation of û"""
    divergence_mode: str = "set"
    """set: a diverging step's reward is divergence_reward; add: divergence_reward is added
    to its penalised reward (the authors' code)"""
    shift_by_h_min: bool = False
    """pay r − κ̃(û − h̃_min) (the authors' code) instead of r − κ̃û"""
    model_loss_kl: str = "none"
    """KL term of ℓ̃ (for κ̃), per transition: none, kl_over_n (ν·KL(q_m ‖ p)/N, the authors'
    code) or kl (ν·KL, the paper's L of eq. 6); ν = joint.kl_weight"""
    standardize_inputs: bool = True
    """standardise û's inputs by the offline data's mean and std (false: raw, the authors')"""
    model_loss_weighting: str = "per_task"
    """how the importance weights ŵ enter ℓ̃ (for κ̃): per_task (eq. 6: a weighted mean of
    each task's losses, then the mean over tasks), joint (one weighted mean over every
    transition, which weights each task by its Σₙŵ) or unnormalised (the mean of ŵ·ℓ, the
    authors' code)"""
    conditioning: str = "task"
    """what û reads besides (s, a, z) in the simulation: task (the task's encoding
    (μ_m, log σ²_m), as it was fitted) or belief (the online belief (μ_b, log σ²_b), the
    authors' code)"""
    h_min_z: str = "mean"
    """the z of h̃_min: mean (z = μ_m, as eq. 13 reads) or sample (one z ~ q_m per task, the
    authors' code)"""
    ratio_coef: float = 0.0
    """λ of an extra charge λ·max(log ŵ, 0) per simulated step wherever a density ratio has
    been fitted (the joint iterations): it grows off the offline data, where û stays flat (not
    in the paper; docs/deviations.md). 0: none, the paper's reward"""
    signal: str = "u_hat"
    """what the penalty κ̃·(·) reads (docs/concepts.md, "A model that knows where it is
    wrong"): u_hat (the paper's û), disagreement (the spread of the ensemble's means) or
    max_std (the largest σ any decoder predicts); the last two are put in û's units by
    matching their spread on the validation tasks to the decoder's true NLL there"""
    cutoff_quantile: float | None = None
    """a simulated step whose signal exceeds this quantile of its values on the offline
    transitions ends the episode (terminated) and pays the worst offline reward / (1 − γ),
    the value of staying at the worst forever; 1: above the largest value on the data (the
    rule of MOReL's halt); None: no cut-off"""

    def __post_init__(self) -> None:
        check_field(self, "signal", self.signal in PENALTY_SIGNALS, f"one of {PENALTY_SIGNALS}")
        quantile = self.cutoff_quantile
        check_field(self, "cutoff_quantile", quantile is None or 0 < quantile <= 1, "in (0, 1]")
        check_field(self, "c", self.c >= 0, ">= 0")
        check_field(self, "state_bound_factor", self.state_bound_factor > 0, "> 0")
        modes = ("set", "add")
        check_field(self, "divergence_mode", self.divergence_mode in modes, f"one of {modes}")
        kls = ("none", "kl_over_n", "kl")
        check_field(self, "model_loss_kl", self.model_loss_kl in kls, f"one of {kls}")
        weightings = ("per_task", "joint", "unnormalised")
        check_field(
            self,
            "model_loss_weighting",
            self.model_loss_weighting in weightings,
            f"one of {weightings}",
        )
        conditionings = ("task", "belief")
        check_field(
            self, "conditioning", self.conditioning in conditionings, f"one of {conditionings}"
        )
        check_field(
            self, "h_min_z", self.h_min_z in ("mean", "sample"), "one of ('mean', 'sample')"
        )
        check_field(self, "ratio_coef", self.ratio_coef >= 0, ">= 0")
        check_field(self, "ratio_coef", self.ratio_coef == 0 or self.c > 0, "0 when penalty.c is 0")


@dataclass
class RatioConfig:
    """Density-ratio model ŵ and its simulated data (Algorithm 3, eq. 14)."""

    hidden: tuple[int, ...] = (32, 32, 32)
    """hidden widths of ŵ (tanh)"""
    clamp: tuple[float, float] = (1e-8, 1e8)
    """output range of ŵ"""
    oversample: int = 4
    """window scheme: sub-envs per task (oversample × horizon > 3N kept N); episodes scheme:
    whole episodes until > oversample × N samples, N kept"""
    fit: FitConfig = field(default_factory=FitConfig)
    """optimisation of ŵ"""
    occupancy_scheme: str = "episodes"
    """simulated data: episodes (restarted episodes cut at the horizon, the authors' code:
    unbiased for the truncated discounted occupancy) or window (one horizon-long window per
    sub-env, restarts included: biased towards early steps)"""
    occupancy_envs: int | None = None
    """sub-envs per task of the episodes scheme (None: oversample)"""
    first_start: str = "initial_law"
    """where each task's first simulated episode starts (the first sub-env of each task):
    initial_law (the family's, as every later episode) or rest (the family's rest_state, e.g.
    the pendulum hanging still at (π, 0), the authors' code)"""
    standardize_inputs: bool = True
    """standardise ŵ's inputs by the offline data's mean and std (false: raw, the authors')"""

    def __post_init__(self) -> None:
        check_field(self, "oversample", self.oversample >= 1, ">= 1")
        starts = ("initial_law", "rest")
        check_field(self, "first_start", self.first_start in starts, f"one of {starts}")
        schemes = ("window", "episodes")
        check_field(self, "occupancy_scheme", self.occupancy_scheme in schemes, f"one of {schemes}")
        if self.occupancy_envs is not None:
            check_field(self, "occupancy_envs", self.occupancy_envs >= 1, ">= 1 or None")
        check_field(
            self,
            "clamp",
            len(self.clamp) == 2 and 0 < self.clamp[0] < self.clamp[1],
            "(low, high) with 0 < low < high",
        )


@dataclass
class JointConfig:
    """The MM loop: Algorithm 2 (outer) with Algorithm 3 (inner) (the paper's Sect. IV)."""

    outer_iterations: int = 2
    """1 = two-stage; 2 = two-stage, then importance-weighted VI and re-planning"""
    iw_iterations: int = 5
    """iterations of Algorithm 3 inside each outer iteration after the first"""
    alpha: float = 0.2
    """weights ŵ^α in the weighted ELBO"""
    kl_weight: float = 1.0
    """ν, the weight of KL(q ‖ p)"""
    warm_start_policy: bool = True
    """start each planning phase from the previous policy"""
    final_ratio_refit: bool = False
    """after the last weighted VAE round, refit ŵ once more with the final model, so the
    iteration's κ̃ uses weights of the model it penalises (the authors' code)"""
    iw_vae_keep: str | None = None
    """best or last: which epoch the importance-weighted VAE fits keep (None: vae_fit.keep)"""
    stop: str = "kept"
    """``"kept"``: end the loop after an outer iteration whose MM step kept the previous agent
    (the next would start from the same agent); ``"never"``: run all ``outer_iterations``"""

    def __post_init__(self) -> None:
        check_field(self, "outer_iterations", self.outer_iterations >= 1, ">= 1")
        check_field(self, "stop", self.stop in JOINT_STOPS, f"one of {JOINT_STOPS}")
        keeps = (None, "best", "last")
        check_field(self, "iw_vae_keep", self.iw_vae_keep in keeps, f"one of {keeps}")
        check_field(self, "iw_iterations", self.iw_iterations >= 1, ">= 1")
        check_field(self, "alpha", 0 <= self.alpha <= 1, "in [0, 1]")
        check_field(self, "kl_weight", self.kl_weight >= 0, ">= 0")


@dataclass
class ObjectiveConfig:
    """The unified objective J and the monotone MM loop (docs/concepts.md, "The MM loop").

    J(π; model) is the penalised discounted return in the simulation BAMDP, from the belief
    prior, over ``episodes`` episodes stratified over the tasks, on common random numbers.
    The planner keeps its best checked iterate by J (``sac.check_every``). Between outer
    iterations, with ``mm_test="iteration"``, the new agent (policy and model) replaces the
    previous one only if ``J(new; new model) ≥ J(previous; previous model) − SE`` of their
    paired difference, so the bound never falls over a whole iteration; otherwise the
    previous agent is restored, its policy and the model its belief runs on.
    """

    episodes: int = 200
    """episodes of each J estimate (one per sub-env of the estimator's env)"""
    seed: int = 424242
    """common-random-number seed of every estimate, offset by the run's seed"""
    accept_if_not_worse: bool = True
    """the MM step between iterations (off: the new agent always replaces the previous)"""
    mm_test: str = "iteration"
    """``"iteration"``: the new agent against the previous agent in its own model (the whole
    iteration); ``"policy"``: the new policy against the previous one, both in the new model
    (the policy half only; the model step is always taken)"""

    def __post_init__(self) -> None:
        check_field(self, "episodes", self.episodes >= 2, ">= 2")
        check_field(self, "mm_test", self.mm_test in MM_TESTS, f"one of {MM_TESTS}")


@dataclass
class EvalConfig:
    """Evaluation in the real BAMDP (the paper's Sect. V-B)."""

    num_tasks: int = 100
    """freshly sampled tasks"""
    seed_offset: int = 10_000
    """evaluation tasks are drawn with seed + seed_offset (paired across methods)"""

    def __post_init__(self) -> None:
        check_field(self, "num_tasks", self.num_tasks >= 1, ">= 1")


@dataclass
class BoundsConfig:
    """Reference policies evaluated like the methods, to read results as a fraction of the gap."""

    random: bool = True
    """evaluate a uniform-random policy"""
    oracle: bool = False
    """train and evaluate SAC in the real family with the true parameters in its state"""
    oracle_transitions: int = 100_000
    """SAC budget of the oracle"""
    oracle_best_iterate: bool = True
    """with sac.check_every, the oracle returns its best checked iterate by its discounted
    return on objective.episodes real episodes (tasks and starts drawn apart from the
    evaluation's); False: its last iterate"""
    oracle_patience: int = 0
    """with those checks: the oracle stops training once this many checks in a row (one every
    sac.check_every transitions) have not beaten its best; 0: all oracle_transitions"""

    def __post_init__(self) -> None:
        check_field(self, "oracle_transitions", self.oracle_transitions > 0, "> 0")
        check_field(self, "oracle_patience", self.oracle_patience >= 0, ">= 0")


@dataclass
class LoggerConfig:
    """Where scalars and figures go (torchrl.record.loggers)."""

    backend: str = "wandb"
    """wandb (offline unless WANDB_MODE says otherwise), csv or none"""
    project: str = "iwvi"
    """wandb project"""
    mode: str = "offline"
    """wandb mode: offline, online or disabled"""

    def __post_init__(self) -> None:
        backends, modes = ("wandb", "csv", "none"), ("offline", "online", "disabled")
        check_field(self, "backend", self.backend in backends, f"one of {backends}")
        check_field(self, "mode", self.mode in modes, f"one of {modes}")


@dataclass
class PredictionConfig:
    """How the policy-evaluation experiment (Sect. V-A) rolls the target policy out."""

    initial_state: list[float] = field(default_factory=lambda: [math.pi, 0.0])
    """start of every real and simulated rollout (pendulum: hanging down, at rest)"""
    samples: int = 8
    """stochastic model rollouts per task"""
    target_viscosity: float = 0.0
    """the viscosity the swing-up target policy is designed for"""

    def __post_init__(self) -> None:
        _require(self.samples >= 1, "prediction.samples", self.samples, ">= 1")
        _require(
            self.target_viscosity >= 0,
            "prediction.target_viscosity",
            self.target_viscosity,
            ">= 0",
        )
