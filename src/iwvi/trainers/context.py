"""The run context: config, task family, logger and the builders of the pluggable pieces.

:func:`make_run_state` builds the models a run starts from; :class:`RunContext` holds what
the phases need besides the state: the config, the family, the logger, and two builders a
user may replace, ``belief(state)`` (the online belief updater) and
``planner(state, init_state, seed)`` (the SAC planner in the simulation BAMDP).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.modules import ProbabilisticActor

from iwvi.config import RunConfig
from iwvi.data.validate import validate_dataset
from iwvi.envs import (
    LearnedBAMDP,
    SimulatedReward,
    SimulationBAMDPEnv,
    offline_starts,
    offline_state_bound,
    offline_transitions,
    prefix_beliefs,
)
from iwvi.models.bamdp import BAMDPModel
from iwvi.models.belief import BeliefUpdater
from iwvi.models.conditioned import DensityRatioModel, PenaltyModel
from iwvi.models.ensemble import EnsembleSignal
from iwvi.planning import ObjectiveEstimator, Planner, SACPlanner, stratified_tasks
from iwvi.planning.bookkeeping import load_actor
from iwvi.planning.modules import make_sac_modules
from iwvi.tasks.base import TaskFamily
from iwvi.trainers.builders import make_belief
from iwvi.trainers.state import RunState
from iwvi.utils.logging import SafeLogger
from iwvi.utils.threads import ThreadPlan

__all__ = [
    "POLICY_OBS_KEYS",
    "RunContext",
    "make_model",
    "make_penalty",
    "make_ratio",
    "make_run_state",
]

POLICY_OBS_KEYS = ("observation", ("belief", "loc"), ("belief", "log_var"))
"""What the planned policy sees: the augmented state (s, μ_b, log σ²_b)."""


def make_model(config: RunConfig, family: TaskFamily) -> BAMDPModel:
    """The BAMDP model of ``config.model`` for ``family``'s spaces."""
    return BAMDPModel(family.state_dim, family.action_dim, config.model, family.angle_dims)


def make_penalty(config: RunConfig, family: TaskFamily) -> PenaltyModel:
    """û of ``config.penalty``."""
    return PenaltyModel(
        family.state_dim,
        family.action_dim,
        config.model.z_dim,
        config.penalty.hidden,
        standardize_inputs=config.penalty.standardize_inputs,
    )


def make_ratio(config: RunConfig, family: TaskFamily) -> DensityRatioModel:
    """ŵ of ``config.ratio``."""
    return DensityRatioModel(
        family.state_dim,
        family.action_dim,
        config.model.z_dim,
        config.ratio.hidden,
        tuple(config.ratio.clamp),
        standardize_inputs=config.ratio.standardize_inputs,
    )


def make_run_state(
    config: RunConfig,
    family: TaskFamily,
    data: TensorDictBase,
    model: BAMDPModel | None = None,
    penalty: PenaltyModel | None = None,
    ratio: DensityRatioModel | None = None,
    target_policy: TensorDictModuleBase | None = None,
) -> RunState:
    """A fresh :class:`RunState`: ``data`` validated, the models built from ``config``
    (initial weights from ``config.seed`` alone) unless passed in.

    Example:
        >>> from iwvi.data import collect_offline_dataset
        >>> from iwvi.tasks import ViscousPendulum
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=25, num_transitions=10)
        >>> state = make_run_state(RunConfig(), ViscousPendulum(), data)
        >>> state.valid_data.batch_size
        torch.Size([20, 10])
    """
    device = torch.device(config.device)
    data = validate_dataset(data, family).to(device)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(config.seed)
        model = model if model is not None else make_model(config, family)
        penalty = penalty if penalty is not None else make_penalty(config, family)
        ratio = ratio if ratio is not None else make_ratio(config, family)
    return RunState(
        data=data,
        num_validation=config.data.num_validation,
        model=model.to(device),
        penalty=penalty.to(device),
        ratio=ratio.to(device),
        state_bound=offline_state_bound(data, config.penalty.state_bound_factor),
        target_policy=target_policy,
    )


@dataclass
class RunContext:
    """What phases need besides the :class:`RunState`.

    Args:
        config: the run's typed config.
        family: the task family of the data.
        logger: a torchrl logger (wrapped in :class:`~iwvi.utils.SafeLogger`) or ``None``.
        belief: ``belief(state) -> BeliefUpdater``; default :meth:`default_belief`.
        planner: ``planner(state, init_state, seed, log_prefix="sac")``, any
            :class:`~iwvi.planning.Planner`; default :meth:`default_planner` (SAC).
        actor: ``actor(state)``, the policy of ``state.policy_state`` (what the planner's
            ``warm_start_state()`` returned) as a TensorDictModule; default
            :meth:`default_actor` (the SAC actor, nothing else built). Replace it with the
            planner.
        checkpoint: ``checkpoint()`` writes the run's checkpoint now, for a phase that saves
            its progress while it runs (``state.phase_progress``; planning does); the
            :class:`~iwvi.trainers.Trainer` running the phases sets it (``None``: no
            checkpoints inside phases).
        threads: torch threads per part (:class:`~iwvi.utils.threads.ThreadPlan`; the
            recipes plan it from ``config.threads``); default one thread everywhere.
    """

    config: RunConfig
    family: TaskFamily
    logger: SafeLogger | None = None
    belief: Callable[[RunState], BeliefUpdater] | None = None
    planner: Callable[..., Planner] | None = None
    actor: Callable[[RunState], TensorDictModuleBase] | None = None
    checkpoint: Callable[[], None] | None = None
    threads: ThreadPlan = field(default_factory=ThreadPlan)

    def __post_init__(self) -> None:
        if self.logger is not None and not isinstance(self.logger, SafeLogger):
            self.logger = SafeLogger(self.logger)  # a failing logger must not stop training
        self.belief = self.belief or self.default_belief
        self.planner = self.planner or self.default_planner
        self.actor = self.actor or self.default_actor

    @property
    def device(self) -> torch.device:
        return torch.device(self.config.device)

    def log_scalar(self, name: str, value: float, step: int) -> None:
        """Logs one scalar when a logger is attached."""
        if self.logger is not None:
            self.logger.log_scalar(name, float(value), step=step)

    def default_belief(self, state: RunState) -> BeliefUpdater:
        """The belief of ``config.belief`` over the current decoder and β⁰ (building it fits
        nothing: β⁰ comes from the phase that fitted it)."""
        prior = state.prior
        if prior is None:
            raise RuntimeError(
                "no β⁰ has been fitted yet: a belief needs a penalty-and-prior phase (or a "
                "model fit with fit_prior=True) first"
            )
        return make_belief(
            self.config.belief,
            state.model.decoder,
            prior.loc,
            prior.log_var,
            self.family.horizon,
            prior.mixture,
        )

    def learned_bamdp(self, state: RunState, belief: BeliefUpdater | None = None) -> LearnedBAMDP:
        """The learned BAMDP of the run so far: the family, the model, the tasks' encodings,
        the belief (``belief``, or the one :attr:`belief` builds) and the offline state bound."""
        return LearnedBAMDP(
            self.family,
            state.model,
            state.task_loc,
            state.task_log_var,
            self.belief(state) if belief is None else belief,
            state.state_bound,
        )

    def error_signal(self, state: RunState) -> TensorDictModuleBase:
        """The module writing the model-error signal of ``penalty.signal`` at a simulated
        step (its key: ``out_keys[0]``): û (reading the task's encoding or, with
        ``penalty.conditioning="belief"``, the online belief), or the ensemble's
        :class:`~iwvi.models.ensemble.EnsembleSignal` reading ``(s, a, z)``."""
        config = self.config.penalty
        if config.signal != "u_hat":
            signal = EnsembleSignal(state.model, config.signal)
            return TensorDictModule(
                signal, in_keys=["observation", "action", "z"], out_keys=["signal"]
            )
        if config.conditioning == "belief":
            keys = ["observation", "action", "z", ("belief", "loc"), ("belief", "log_var")]
            return TensorDictModule(
                state.penalty.net, in_keys=keys, out_keys=state.penalty.out_keys
            )
        return state.penalty

    def simulated_reward(self, state: RunState, penalised: bool = True) -> SimulatedReward:
        """The planner's reward, the one owner of what a simulated step pays: κ̃ times the
        error signal (:meth:`error_signal`: û, shifted by h̃_min with
        ``penalty.shift_by_h_min``, or the ensemble's signal in û's units), plus
        ``penalty.ratio_coef`` · max(log ŵ, 0) of the run's last ŵ once one has been fitted
        (every agent's J, a kept one's too, then pays it), the cut-off of
        ``penalty.cutoff_quantile`` and the divergence rule of ``config.penalty``.
        ``penalised=False``: neither penalty, charge nor cut-off (the divergence rule stays)."""
        config = self.config.penalty
        signal = self.error_signal(state)
        calibration = state.signal_calibration or {}
        charged = penalised and config.ratio_coef > 0 and state.ratio_fits > 0
        cut = penalised and config.cutoff_quantile is not None
        if config.signal == "u_hat":
            coef, shift = state.kappa, state.h_min if config.shift_by_h_min else 0.0
        else:
            coef, shift = state.kappa * calibration["scale"], 0.0
        return SimulatedReward(
            signal if penalised else None,
            coef=coef if penalised else 0.0,
            shift=shift,
            key=signal.out_keys[0],
            divergence_reward=config.divergence_reward,
            divergence_mode=config.divergence_mode,
            ratio=state.ratio if charged else None,
            ratio_coef=config.ratio_coef if charged else 0.0,
            ratio_key=state.ratio.out_keys[0],
            cutoff=signal if cut else None,
            cutoff_key=signal.out_keys[0],
            cutoff_threshold=calibration["threshold"] if cut else float("inf"),
            cutoff_reward=calibration["floor"] if cut else 0.0,
        )

    def simulation_env(
        self,
        state: RunState,
        num_envs: int,
        penalised: bool = True,
        task_assignment: torch.Tensor | None = None,
    ) -> SimulationBAMDPEnv:
        """The simulation BAMDP of :meth:`learned_bamdp` paying :meth:`simulated_reward`."""
        return SimulationBAMDPEnv(
            self.learned_bamdp(state),
            batch_size=[num_envs],
            reward=self.simulated_reward(state, penalised),
            task_assignment=task_assignment,
            device=self.device,
        )

    def objective(self, state: RunState) -> ObjectiveEstimator:
        """J(π; current model): the penalised simulation BAMDP, ``objective.episodes``
        episodes stratified over the tasks, on the run's common random numbers."""
        config = self.config.objective
        tasks = stratified_tasks(config.episodes, state.task_loc.shape[0], self.device)
        env = self.simulation_env(state, config.episodes, task_assignment=tasks)
        return ObjectiveEstimator(env, self.config.gamma, seed=config.seed + self.config.seed)

    def planning_env(self, state: RunState) -> tuple[SimulationBAMDPEnv, TensorDictBase | None]:
        """The planner's penalised simulation BAMDP (``config.sim``: episodes from the initial
        law, or rollouts branched from the training tasks' offline states with their prefix
        beliefs, truncated after ``sim.rollout_length`` steps) and, with ``sac.real_ratio``,
        the real transitions of SAC's batches (:func:`~iwvi.envs.offline_transitions`)."""
        sim, sac = self.config.sim, self.config.sac
        belief = self.belief(state)
        data, real = state.train_data, None
        if sac.real_ratio > 0:
            real = offline_transitions(self.family, data, prefix_beliefs(belief, data))
        env = SimulationBAMDPEnv(
            self.learned_bamdp(state, belief),
            batch_size=[sac.num_envs or 1],
            reward=self.simulated_reward(state),
            device=self.device,
            starts=offline_starts(belief, data) if sim.branched else None,
            rollout_length=sim.rollout_length,
        )
        return env, real

    def default_planner(
        self, state: RunState, init_state: dict | None, seed: int, log_prefix: str = "sac"
    ) -> SACPlanner:
        """SAC of ``config.sac`` in :meth:`planning_env`, warm-started from ``init_state``
        (``sac.warm_start`` says what is copied) and, with ``sac.check_every``, returning its
        best iterate by J (full-horizon episodes from the initial law)."""
        sac = self.config.sac
        env, real = self.planning_env(state)
        objective = self.objective(state) if sac.check_every else None
        planner = SACPlanner(
            env,
            sac,
            obs_keys=POLICY_OBS_KEYS,
            logger=self.logger,
            objective=objective,
            log_prefix=log_prefix,
            gamma=self.config.gamma,
            seed=seed,
            update_threads=self.threads.update,
            real_transitions=real,
        )
        if init_state is not None:
            planner.warm_start(init_state)
        return planner

    def policy(self, state: RunState) -> TensorDictModuleBase:
        """The target policy (policy evaluation), else the planned policy of
        ``state.policy_state`` (:attr:`actor`)."""
        if state.target_policy is not None:
            return state.target_policy
        if state.policy_state is None:
            raise RuntimeError("no policy has been planned yet")
        return self.actor(state)

    def default_actor(self, state: RunState) -> ProbabilisticActor:
        """The SAC actor of ``state.policy_state`` (built alone, without its planner, env or
        critics' optimiser; the global RNG stream is left as it was)."""
        family, sac = self.family, self.config.sac
        z_dim = state.task_loc.shape[-1]
        observation = Composite(
            observation=Unbounded(family.state_dim),
            belief=Composite(loc=Unbounded(z_dim), log_var=Unbounded(z_dim)),
        )
        action = Bounded(family.action_low, family.action_high, shape=(family.action_dim,))
        angles = family.angle_dims if sac.angle_features else ()
        with torch.random.fork_rng(devices=[]):
            nets = make_sac_modules(
                (observation, action),
                POLICY_OBS_KEYS,
                sac.hidden,
                "action",
                angles,
                sac.angle_turns,
                actor_std=sac.actor_std,
            )
        load_actor(nets.actor, state.policy_state)
        return nets.actor.to(self.device)
