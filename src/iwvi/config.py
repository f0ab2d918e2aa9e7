"""One typed configuration for a run: every hyperparameter with the paper's value as default.

The Hydra YAML files under ``recipes/config`` are views of these dataclasses (registered as
structured configs), so a typo or a wrong type in an override fails before any work starts.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from iwvi.models.bamdp import ModelConfig
from iwvi.models.belief import available_beliefs
from iwvi.planning.config import SACConfig
from iwvi.utils.checks import check_field
from iwvi.utils.checks import require as _require

__all__ = [
    "BeliefConfig",
    "BoundsConfig",
    "DataConfig",
    "EvalConfig",
    "JointConfig",
    "LoggerConfig",
    "ObjectiveConfig",
    "PenaltyConfig",
    "PolicyEvaluationRunConfig",
    "PredictionConfig",
    "RatioConfig",
    "RunConfig",
    "eval_kwargs",
    "task_family",
]


FIT_KEEP = ("best", "last")
"""Which epoch's parameters an early-stopped fit returns."""


@dataclass
class FitConfig:
    """Optimisation settings of one early-stopped fit (defaults: SPEC §3, §5, §7)."""

    lr: float = 5e-4
    """Adam learning rate"""
    patience: int = 100
    """epochs without a validation improvement before stopping"""
    max_epochs: int = 20_000
    """hard cap on epochs"""
    tasks_per_step: int | None = 4
    """tasks per gradient step (the authors' code: 1); None puts all training tasks in one step"""
    min_delta: float = 0.0
    """an improvement must lower the best validation loss by more than this"""
    score_initial: bool = True
    """score the model as it comes in as epoch 0, so a warm start that no epoch improves on
    is kept (off: the best of epochs 1, 2, ... is restored even when all are worse)"""
    keep: str = "best"
    """best: restore the best-scoring epoch's parameters; last: keep the final epoch's (the
    authors' code); early stopping decides when to stop either way"""

    def __post_init__(self) -> None:
        for name in ("lr", "patience", "max_epochs"):
            check_field(self, name, getattr(self, name) > 0, "> 0")
        if self.tasks_per_step is not None:
            check_field(self, "tasks_per_step", self.tasks_per_step >= 1, ">= 1 or None")
        check_field(self, "min_delta", self.min_delta >= 0, ">= 0")
        check_field(self, "keep", self.keep in FIT_KEEP, f"one of {FIT_KEEP}")


VAMP_FIT = FitConfig(lr=1e-2, patience=50, max_epochs=1000, tasks_per_step=None)
"""Default optimisation of the VampPrior's pseudo-inputs: full-batch Adam steps, early-stopped."""


@dataclass
class DataConfig:
    """Offline data (SPEC §2)."""

    num_tasks: int = 100
    """M: tasks in the offline data"""
    num_transitions: int = 200
    """N: transitions per task (one episode of the behaviour policy)"""
    num_validation: int = 20
    """tasks 0..num_validation-1 validate every fit; the rest train"""
    path: str | None = None
    """load this saved dataset instead of collecting one"""

    def __post_init__(self) -> None:
        check_field(self, "num_tasks", self.num_tasks >= 2, ">= 2")
        check_field(self, "num_transitions", self.num_transitions >= 1, ">= 1")
        check_field(
            self,
            "num_validation",
            1 <= self.num_validation < self.num_tasks,
            f"in [1, num_tasks={self.num_tasks})",
        )


@dataclass
class BeliefConfig:
    """The online belief updater (SPEC §4)."""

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
        kinds = available_beliefs()
        _require(self.kind in kinds, "belief.kind", self.kind, f"one of {kinds}")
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
    """Penalty model û and κ̃ (SPEC §5)."""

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

    def __post_init__(self) -> None:
        check_field(self, "c", self.c >= 0, ">= 0")
        check_field(self, "state_bound_factor", self.state_bound_factor > 0, "> 0")
        modes = ("set", "add")
        check_field(self, "divergence_mode", self.divergence_mode in modes, f"one of {modes}")
        kls = ("none", "kl_over_n", "kl")
        check_field(self, "model_loss_kl", self.model_loss_kl in kls, f"one of {kls}")


@dataclass
class RatioConfig:
    """Density-ratio model ŵ and its simulated data (SPEC §7)."""

    hidden: tuple[int, ...] = (32, 32, 32)
    """hidden widths of ŵ (tanh)"""
    clamp: tuple[float, float] = (1e-8, 1e8)
    """output range of ŵ"""
    oversample: int = 4
    """window scheme: sub-envs per task (oversample × horizon > 3N kept N); episodes scheme:
    whole episodes until > oversample × N samples, N kept"""
    fit: FitConfig = field(default_factory=FitConfig)
    """optimisation of ŵ"""
    occupancy_scheme: str = "window"
    """simulated data: window (one horizon-long window per sub-env, restarts included) or
    episodes (restarted episodes cut at the horizon, the authors' code)"""
    occupancy_envs: int | None = None
    """sub-envs per task of the episodes scheme (None: oversample)"""
    standardize_inputs: bool = True
    """standardise ŵ's inputs by the offline data's mean and std (false: raw, the authors')"""

    def __post_init__(self) -> None:
        check_field(self, "oversample", self.oversample >= 1, ">= 1")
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
    """The MM loop: Algorithm 2 (outer) with Algorithm 3 (inner) (SPEC §7)."""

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

    def __post_init__(self) -> None:
        check_field(self, "outer_iterations", self.outer_iterations >= 1, ">= 1")
        keeps = (None, "best", "last")
        check_field(self, "iw_vae_keep", self.iw_vae_keep in keeps, f"one of {keeps}")
        check_field(self, "iw_iterations", self.iw_iterations >= 1, ">= 1")
        check_field(self, "alpha", 0 <= self.alpha <= 1, "in [0, 1]")
        check_field(self, "kl_weight", self.kl_weight >= 0, ">= 0")


@dataclass
class ObjectiveConfig:
    """The unified objective J and the monotone MM loop (SPEC §9).

    J(π; model) is the penalised discounted return in the simulation BAMDP, from the belief
    prior, over ``episodes`` episodes stratified over the tasks, on common random numbers.
    The planner keeps its best checked iterate by J (``sac.check_every``); between outer
    iterations the new policy replaces the previous one only if
    ``J(new; new model) ≥ J(previous; new model) − SE`` of their paired difference.
    """

    episodes: int = 200
    """episodes of each J estimate (one per sub-env of the estimator's env)"""
    seed: int = 424242
    """common-random-number seed of every estimate, offset by the run's seed"""
    accept_if_not_worse: bool = True
    """the MM step between iterations (off: the new policy always replaces the previous)"""

    def __post_init__(self) -> None:
        check_field(self, "episodes", self.episodes >= 2, ">= 2")


@dataclass
class EvalConfig:
    """Evaluation in the real BAMDP (SPEC §8)."""

    num_tasks: int = 100
    """freshly sampled tasks"""
    seed_offset: int = 10_000
    """evaluation tasks are drawn with seed + seed_offset (paired across methods)"""
    gamma: float = 0.99
    """discount of the reported return"""

    def __post_init__(self) -> None:
        check_field(self, "num_tasks", self.num_tasks >= 1, ">= 1")
        check_field(self, "gamma", 0 < self.gamma <= 1, "in (0, 1]")


def eval_kwargs(config: RunConfig, device=None) -> dict:
    """Arguments of ``evaluate_in_real_bamdp`` for a run: the same tasks for every method."""
    return {
        "num_tasks": config.eval.num_tasks,
        "seed": config.seed + config.eval.seed_offset,
        "gamma": config.eval.gamma,
        "device": device if device is not None else config.device,
    }


@dataclass
class BoundsConfig:
    """Reference policies evaluated like the methods, to read results as a fraction of the gap."""

    random: bool = True
    """evaluate a uniform-random policy"""
    oracle: bool = False
    """train and evaluate SAC in the real family with the true parameters in its state"""
    oracle_transitions: int = 100_000
    """SAC budget of the oracle"""

    def __post_init__(self) -> None:
        check_field(self, "oracle_transitions", self.oracle_transitions > 0, "> 0")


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


PRESETS = ("default", "paper")
"""The presets of ``recipes/config/preset/`` (docs/deviations.md, "Presets")."""


@dataclass
class RunConfig:
    """A whole run of the joint (or, with one outer iteration, two-stage) method."""

    name: str = "joint"
    """method name used in the run directory: joint or two_stage"""
    task: str = "pendulum"
    """task family name (pendulum, cartpole, or one registered by the user)"""
    variant: str = "paper"
    """paper (the appendix) or ref (the authors' code) settings of the family"""
    family: str | None = None
    """your own family (required by task=custom): an import path module:Class of a TaskFamily
    subclass (a module of the working directory or PYTHONPATH) or a name registered with
    iwvi.tasks.register_family or installed as an iwvi.task_families entry point; None: the
    registered family named task"""
    seed: int = 0
    """seeds data collection, every fit, planning and evaluation"""
    device: str = "cpu"
    """torch device of every model and env"""
    run_dir: str = "runs/${name}/${task}/seed${seed}"
    """artefacts, checkpoints and logs; a rerun of the same command resumes here"""
    overwrite: bool = False
    """allow starting afresh in a run_dir that holds another config's artefacts"""
    progress: bool = True
    """tqdm bars"""
    preset: str = "default"
    """which preset the run's settings started from: ``default`` (this project's choices)
    or ``paper`` (the paper's and the authors' code's; ``recipes/config/preset/``)"""
    hooks: list[str] = field(default_factory=list)
    """extra trainer ops as ``"module:function"`` import paths, each called with the trainer
    (given on the command line; never read back from a saved run)"""
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    vae_fit: FitConfig = field(default_factory=FitConfig)
    belief: BeliefConfig = field(default_factory=BeliefConfig)
    penalty: PenaltyConfig = field(default_factory=PenaltyConfig)
    ratio: RatioConfig = field(default_factory=RatioConfig)
    sac: SACConfig = field(default_factory=lambda: SACConfig(num_envs=8, angle_features=True))
    """SAC in the simulation BAMDP; 8 parallel envs, each env step followed by 8 updates; the
    trainer runs it on ``device`` (``sac.device`` is for the planner used on its own)"""
    joint: JointConfig = field(default_factory=JointConfig)
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    bounds: BoundsConfig = field(default_factory=BoundsConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)

    def __post_init__(self) -> None:
        from iwvi.tasks.registry import available_families, family_class

        check_field(self, "preset", self.preset in PRESETS, f"one of {PRESETS}")

        families = available_families()
        if self.task == "custom":
            check_field(
                self,
                "family",
                self.family is not None,
                "an import path module:Class of your TaskFamily subclass (task=custom needs "
                f"family=...) or one of {families}",
            )
        if self.family is None:
            check_field(
                self,
                "task",
                self.task in families,
                f"one of {families} (or a family registered with iwvi.tasks.register_family), "
                "or task=custom with family=module:Class",
            )
        else:  # the family names the class; task only labels the run (and its directory)
            try:
                chosen = family_class(self.family)
            except ValueError as err:
                raise ValueError(f"{type(self).__name__}: {err}") from None
            if self.task in families and family_class(self.task) is not chosen:
                check_field(
                    self,
                    "task",
                    False,
                    f"task=custom (or a name of your own) with family={self.family!r}; "
                    f"{self.task!r} is the registered {family_class(self.task).__name__}",
                )
        try:  # the variant is checked by the registry; building a family costs nothing
            task_family(self)
        except ValueError as err:
            raise ValueError(f"{type(self).__name__}: {err}") from None


def task_family(config: RunConfig):
    """The run's task family: ``config.family`` if set, else the family named ``config.task``.

    Example:
        >>> task_family(RunConfig(task="cartpole", variant="ref")).params
        UniformBox(pole_mass=[0.05, 0.3], pole_length=[0.3, 0.4])
    """
    from iwvi.tasks.registry import make_family

    spec = config.family if config.family is not None else config.task
    return make_family(spec, variant=config.variant)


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


@dataclass
class PolicyEvaluationRunConfig(RunConfig):
    """A policy-evaluation run: model fits for a fixed target policy, plain then IW."""

    name: str = "policy_evaluation"
    prediction: PredictionConfig = field(default_factory=PredictionConfig)
