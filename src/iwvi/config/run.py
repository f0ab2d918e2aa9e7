"""The run's config: every section, the task, the seed, the device and the preset."""

from __future__ import annotations

from dataclasses import dataclass, field

from iwvi.config.fit import FitConfig
from iwvi.config.model import ModelConfig
from iwvi.config.sac import SACConfig
from iwvi.config.sections import (
    BeliefConfig,
    BoundsConfig,
    DataConfig,
    EvalConfig,
    JointConfig,
    LoggerConfig,
    ObjectiveConfig,
    PenaltyConfig,
    PredictionConfig,
    RatioConfig,
)
from iwvi.config.sim import SimConfig
from iwvi.utils.checks import check_field

__all__ = ["PRESETS", "PolicyEvaluationRunConfig", "RunConfig", "eval_kwargs", "task_family"]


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
    """paper (the appendix), ref (the authors' parameter and initial laws) or authors (the
    authors' environment as a whole, what preset=paper runs: for the cart-pole their pole
    lengths, initial law and post-step reward) settings of the family"""
    family: str | None = None
    """your own family (required by task=custom): an import path module:Class of a TaskFamily
    subclass (a module of the working directory or PYTHONPATH) or a name registered with
    iwvi.tasks.register_family or installed as an iwvi.task_families entry point; None: the
    registered family named task"""
    seed: int = 0
    """seeds data collection, every fit, planning and evaluation"""
    device: str = "cpu"
    """torch device of every model, env and replay buffer"""
    gamma: float = 0.99
    """γ of the BAMDP: SAC's soft Bellman target, the occupancy data's stopping (1 − γ),
    κ̃ (eq. 13), the objective J and the evaluation's discounted return"""
    run_dir: str = "runs/${name}/${task}/seed${seed}"
    """artefacts, checkpoints and logs; a rerun of the same command resumes here"""
    overwrite: bool = False
    """allow starting afresh in a run_dir that holds another config's artefacts"""
    progress: bool = True
    """tqdm bars"""
    threads: str = "auto"
    """torch threads: ``auto`` gives the SAC gradient updates the cores this job may use
    (divided among the jobs a launcher runs side by side) and one thread to everything else;
    a number sets the update threads; ``1`` is one thread everywhere (iwvi.utils.threads)"""
    checkpoint_every: int = 10_000
    """transitions between the checkpoints a planning phase writes while it runs (a killed
    run resumes inside that phase); 0: checkpoints only between phases"""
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
    """SAC in the simulation BAMDP; 8 parallel envs, each env step followed by 8 updates; its
    γ, device and seed are the run's (``gamma``, ``device``, and a seed drawn per phase)"""
    sim: SimConfig = field(default_factory=SimConfig)
    """where the planner's rollouts start and how long they run"""
    joint: JointConfig = field(default_factory=JointConfig)
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    bounds: BoundsConfig = field(default_factory=BoundsConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)

    def __post_init__(self) -> None:
        from iwvi.tasks.registry import available_families, family_class

        check_field(self, "gamma", 0 < self.gamma < 1, "in (0, 1)")
        check_field(self, "preset", self.preset in PRESETS, f"one of {PRESETS}")
        check_field(self, "checkpoint_every", self.checkpoint_every >= 0, ">= 0")
        check_field(
            self.penalty,
            "signal",
            self.penalty.signal != "disagreement" or self.model.ensemble > 1,
            "u_hat or max_std with model.ensemble=1 (disagreement needs model.ensemble >= 2)",
        )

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
            family = task_family(self)
        except ValueError as err:
            raise ValueError(f"{type(self).__name__}: {err}") from None
        if self.data.initial_low is not None:
            check_field(
                self.data,
                "initial_low",
                len(self.data.initial_low) == family.state_dim,
                f"{family.state_dim} bounds, one per state dimension "
                f"({', '.join(family.state_names)}) of task={self.task!r}",
            )


def task_family(config: RunConfig):
    """The run's task family: ``config.family`` if set, else the family named ``config.task``.

    Example:
        >>> task_family(RunConfig(task="cartpole", variant="ref")).params
        UniformBox(pole_mass=[0.05, 0.3], pole_length=[0.3, 0.4])
    """
    from iwvi.tasks.registry import make_family

    spec = config.family if config.family is not None else config.task
    return make_family(spec, variant=config.variant)


def eval_kwargs(config: RunConfig, device=None) -> dict:
    """Arguments of ``evaluate_in_real_bamdp`` for a run: the same tasks for every method."""
    return {
        "num_tasks": config.eval.num_tasks,
        "seed": config.seed + config.eval.seed_offset,
        "gamma": config.gamma,
        "device": device if device is not None else config.device,
    }


@dataclass
class PolicyEvaluationRunConfig(RunConfig):
    """A policy-evaluation run: model fits for a fixed target policy, plain then IW."""

    name: str = "policy_evaluation"
    prediction: PredictionConfig = field(default_factory=PredictionConfig)
