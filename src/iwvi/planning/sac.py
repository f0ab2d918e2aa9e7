"""Soft actor-critic planning in a batched TorchRL env (the simulation BAMDP, or a real one).

The planner collects with TorchRL's ``Collector`` and ``RewardSum`` (a
:class:`~iwvi.planning.collection.StepCollector`; uniform random actions during the warm-up),
stores transitions in a TorchRL replay buffer and takes ``B × utd_ratio`` gradient steps after
every ``env.step`` of a batch-``B`` env, so updates/transitions = ``utd_ratio``.
Targets bootstrap through truncation (the horizon) but not through termination (e.g. the
simulation's divergence), because both update paths read ``("next", "terminated")``.

The gradient steps are :class:`~iwvi.planning.update.SACUpdate`'s: ``"sacloss"`` (TorchRL's
``SACLoss`` + autograd, the reference) or ``"fused"`` (the default, same losses and gradients).
With an :class:`~iwvi.planning.ObjectiveEstimator`, a phase (one :meth:`SACPlanner.train`
call) checks the objective J of its policy every ``config.check_every`` transitions and at
its end (a warm-started phase checks its starting policy first) and returns the best checked
iterate, its networks and Adam state loaded back (docs/concepts.md, "The MM loop"); the
checks use their own random streams, so the training is the same with or without them.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.modules import ProbabilisticActor
from torchrl.record.loggers import Logger
from tqdm.auto import tqdm

from iwvi.config.sac import SACConfig
from iwvi.planning.bookkeeping import (
    NETWORK_PREFIXES,
    IterateSelector,
    ObjectiveCheck,
    RunningSums,
    clone_state,
    finished_episodes,
    finite,
    load_warm_start,
    planner_report,
)
from iwvi.planning.collection import StepCollector
from iwvi.planning.objective import ObjectiveEstimator
from iwvi.planning.progress import TrainProgress, load_rng_state, rng_state
from iwvi.planning.update import SACUpdate, replay_layout

__all__ = ["SACPlanner"]

_ACTION = "action"


class SACPlanner:
    """SAC with TorchRL pieces (``SACLoss``, ``SoftUpdate``, replay buffer) on a batched env.

    Args:
        env: a TorchRL env with ``batch_size == [B]`` and a bounded action spec.
        config: hyperparameters.
        obs_keys: observation entries the policy and critics read (concatenated).
        logger: optional TorchRL logger for losses, rewards and episode returns.
        init_state: a :meth:`policy_state` or :meth:`warm_start_state` to warm-start from
            (:meth:`warm_start` with ``config.warm_start``).
        objective: an estimator of J for the best-iterate checks (``None``: no checks).
        log_prefix: prefix of the logged keys (``"it1/sac"`` logs ``"it1/sac/loss_qvalue"``).
        angle_dims: angle columns of the concatenated observation for
            ``config.angle_features``; ``None``: ``env.family.angle_dims`` (which index the
            first observation key, the state).
        gamma: the discount of the soft Bellman target (the BAMDP's γ).
        seed: seeds torch's global RNG (network init, exploration, replay sampling) and
            the env. The networks and the replay buffer live on ``env.device``.
        update_threads: torch threads of the gradient updates (collection keeps the
            caller's); see :mod:`iwvi.utils.threads`.
        real_transitions: real transitions in the replay's layout (``obs_keys``, the action,
            and ``("next", ...)`` of the obs keys, reward, done and terminated), of which
            every gradient step's batch takes ``config.real_batch``
            (:func:`~iwvi.envs.offline_transitions`; needed when ``config.real_ratio > 0``).

    Example:
        >>> from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
        >>> env = TaskFamilyEnv(ViscousPendulum(), batch_size=[4])
        >>> cfg = SACConfig(hidden=(16, 16), batch_size=8, warmup_transitions=16,
        ...     total_transitions=32)
        >>> planner = SACPlanner(env, cfg)
        >>> stats = planner.train(progress=False)
        >>> stats["transitions"], stats["updates"]
        (32, 16)
    """

    def __init__(
        self,
        env: EnvBase,
        config: SACConfig | None = None,
        obs_keys: Sequence[NestedKey] = ("observation",),
        logger: Logger | None = None,
        init_state: Mapping[str, Any] | None = None,
        objective: ObjectiveEstimator | None = None,
        log_prefix: str = "sac",
        angle_dims: Sequence[int] | None = None,
        *,
        gamma: float = 0.99,
        seed: int = 0,
        update_threads: int = 1,
        real_transitions: TensorDictBase | None = None,
    ) -> None:
        config = config if config is not None else SACConfig()
        if update_threads < 1:
            raise ValueError(f"update_threads={update_threads}; expected >= 1")
        self.update_threads = int(update_threads)
        if env.batch_dims != 1:
            raise ValueError(f"env.batch_size={list(env.batch_size)}; expected [B] (one dim)")
        if config.num_envs is not None and env.batch_size[0] != config.num_envs:
            raise ValueError(
                f"env.batch_size={list(env.batch_size)} but config.num_envs={config.num_envs}"
            )
        self.env, self.config, self.logger = env, config, logger
        self.objective, self.log_prefix = objective, log_prefix
        self.obs_keys = list(obs_keys)
        self.num_envs = env.batch_size[0]
        if not 0 <= gamma <= 1:
            raise ValueError(f"gamma={gamma}; expected in [0, 1]")
        self.gamma = float(gamma)
        self.device = torch.device(env.device if env.device is not None else "cpu")
        torch.manual_seed(seed)
        env.set_seed(seed)

        self.learner = learner = SACUpdate.build(env, config, self.obs_keys, angle_dims, gamma)
        """The gradient steps (:class:`~iwvi.planning.update.SACUpdate`): networks, loss,
        Adam, target update and the fused or graphed path; ``learner.bf16`` says whether the
        update runs its hidden layers in bfloat16 (``config.bf16`` resolved)."""
        self.loss_module, self.optimizer = learner.loss_module, learner.optimizer
        self.target_updater, self.features, self.bf16 = (
            learner.target_updater,
            learner.features,
            learner.bf16,
        )
        self.replay_buffer = TensorDictReplayBuffer(
            storage=LazyTensorStorage(config.buffer_capacity, device=self.device)
        )
        self._keys = [
            *self.obs_keys,
            _ACTION,
            *[("next", key) for key in self.obs_keys],
            ("next", "reward"),
            ("next", "done"),
            ("next", "terminated"),
        ]
        self.real = replay_layout(config, real_transitions, self._keys, self.device)
        """The real transitions of the mixed batches (``None``: simulated only)."""
        self.transitions = 0
        self.updates = 0
        self._steps: StepCollector | None = None
        self._warm = False
        self._resumed: TrainProgress | None = None
        self.checks: list[ObjectiveCheck] = []
        """The objective checks of the last :meth:`train` call (empty without checks)."""
        self.kept_check: ObjectiveCheck | None = None
        """The check of the iterate the last :meth:`train` call returned (``None``: the
        last iterate, unchecked)."""
        self._divergence_before = {"diverged": 0, "non_finite": 0}  # of a resumed call
        if init_state is not None:
            self.warm_start(init_state)

    # -- public API ---------------------------------------------------------------------
    @property
    def policy(self) -> ProbabilisticActor:
        """The TorchRL actor (stochastic by default; deterministic under
        ``set_exploration_type(ExplorationType.DETERMINISTIC)``)."""
        return self.loss_module.actor_network

    def policy_state(self) -> dict[str, Any]:
        """Actor, critics and target critics (a state dict), for warm-starting a planner."""
        return {
            key: value
            for key, value in self.loss_module.state_dict().items()
            if key.startswith(NETWORK_PREFIXES)
        }

    def warm_start_state(self) -> dict[str, Any]:
        """A copy of the networks (``"policy"``: a :meth:`policy_state`) and of Adam's
        per-parameter state (``"optimizer"``), for :meth:`warm_start`; tensors, dicts and
        numbers only (``torch.load(weights_only=True)`` reads it)."""
        return {
            "policy": clone_state(self.policy_state()),
            "optimizer": clone_state(self.optimizer.state_dict()["state"]),
        }

    def warm_start(self, state: Mapping[str, Any], mode: str | None = None) -> None:
        """Starts from ``state`` (a :meth:`policy_state` or a :meth:`warm_start_state`).

        Args:
            state: what to start from.
            mode: ``"warm"`` (actor, critics, targets), ``"warm_optimizer"`` (the same and
                Adam's state; needs a :meth:`warm_start_state`) or ``"cold_critic"`` (the
                actor only); ``None``: ``config.warm_start``.
        """
        mode = self.config.warm_start if mode is None else mode
        load_warm_start(self.loss_module, self.optimizer, state, mode)
        self._warm = True

    def state_dict(self) -> dict[str, Any]:
        """Networks, optimisers and counters (the replay buffer is not included)."""
        return {
            "networks": self.loss_module.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "transitions": self.transitions,
            "updates": self.updates,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restores a :meth:`state_dict` checkpoint (collection restarts with new episodes)."""
        self.loss_module.load_state_dict(state["networks"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.transitions, self.updates = int(state["transitions"]), int(state["updates"])
        self._warm = True
        if self._steps is not None:
            self._steps.close()
            self._steps = None

    def train(
        self,
        total_transitions: int | None = None,
        progress: bool = True,
        *,
        checkpoint: Callable[[dict[str, Any]], None] | None = None,
        checkpoint_every: int = 0,
    ) -> dict[str, float]:
        """Collects ``total_transitions`` more transitions (default: the config's) and learns.

        With ``checkpoint``, calls ``checkpoint(phase_state)`` every ``checkpoint_every``
        transitions before the call ends; after :meth:`load_phase_state` of that state, the
        next ``train()`` of a planner built the same way finishes the interrupted call.

        Returns:
            ``transitions`` and ``updates`` (totals so far), and the means over this call
            of ``episode_return`` (finished episodes; NaN if none), ``reward``, ``loss_actor``
            and ``loss_qvalue`` (NaN before the first update). With objective checks also
            ``objective`` and ``objective_stderr`` (J of the returned iterate),
            ``objective_last`` (J of the last iterate), ``objective_checks`` (how many) and
            ``kept_transitions`` (when the returned iterate was checked); the checks are in
            :attr:`checks`, the kept one in :attr:`kept_check` (``check_patience`` may end
            the call early).
        """
        every = self.config.check_every if self.objective is not None else None
        run, self._resumed = self._resumed, None
        if run is None:
            total = (
                self.config.total_transitions if total_transitions is None else total_transitions
            )
            if total <= 0:
                raise ValueError(f"total_transitions={total}; expected > 0")
            interval = self.config.log_interval
            run = TrainProgress.start(
                self.transitions, total, interval, every, self.device, self.updates
            )
            if run.selector is not None and (self._warm or self.transitions > 0):
                self._check(run.selector)  # a warm-started phase: its starting policy is a check
        next_save = self.transitions + checkpoint_every if checkpoint and checkpoint_every else None
        start, desc, done = time.perf_counter(), self.log_prefix, self.transitions - run.first
        bar = tqdm(
            total=run.stop - run.first,
            initial=done,
            disable=not progress,
            desc=desc,
            unit="tr",
            mininterval=2.0,
        )
        with bar:
            while self.transitions < run.stop and not run.stale(self.config.check_patience):
                warmup = self.transitions < self.config.warmup_transitions
                td = self._collect()  # random actions while warmup
                ready = len(self.replay_buffer) >= self.config.batch_size
                learn = ready and not warmup
                losses = self.update(self.num_envs * self.config.utd_ratio) if learn else {}
                finished = finished_episodes(td, StepCollector.return_key)
                for acc in (run.sums, run.window):
                    acc.add_step(td, finished, losses)
                bar.update(self.num_envs)
                if run.selector is not None and self.transitions >= run.next_check:
                    run.next_check += every
                    if self.updates > run.checked_updates:
                        self._check(run.selector)
                        run.checked_updates = self.updates
                if self.transitions >= run.next_log:
                    scalars = run.window.means()
                    seconds = run.seconds + time.perf_counter() - start
                    self._log_scalars(
                        {**finite(scalars), "updates": self.updates, "seconds": seconds}
                    )
                    if run.selector is not None and run.selector.checks:
                        scalars["objective"] = run.selector.checks[-1].mean
                    bar.set_postfix({k: f"{v:.3g}" for k, v in finite(scalars).items()})
                    run.window = RunningSums(self.device)
                    run.next_log += self.config.log_interval
                if next_save is not None and next_save <= self.transitions < run.stop:
                    checkpoint(self._phase_state(run, time.perf_counter() - start))
                    next_save += checkpoint_every
        stats = {"transitions": self.transitions, "updates": self.updates, **run.sums.means()}
        if run.selector is not None and self.updates > run.checked_updates:
            self._check(run.selector)
        return {**stats, **self._keep_best(run.selector)}

    def load_phase_state(self, state: Mapping[str, Any]) -> None:
        """Takes over an interrupted :meth:`train` call from its ``checkpoint`` state
        (networks, Adam, replay buffer, the envs' states and running episodes, random
        streams, checks, sums); the next :meth:`train` finishes it as the uninterrupted call
        would have, bit for bit (a state saved before the collector's carry was checkpointed
        resumes with fresh episodes)."""
        self.load_state_dict(state["planner"])
        self.replay_buffer.load_state_dict(state["replay_buffer"])
        if state.get("collector") is not None:  # the envs where the call left them
            self._steps = self._step_collector(state["collector"])
        load_rng_state(state["rng"], self.device, self.env)
        self._warm = bool(state["warm"])
        self._resumed = TrainProgress.from_state_dict(state["progress"], self.device)
        self._divergence_before = dict(state.get("divergence", self._divergence_before))

    def _phase_state(self, run: TrainProgress, seconds: float) -> dict[str, Any]:
        """What :meth:`load_phase_state` needs to continue the call ``run``."""
        return {
            "planner": self.state_dict(),
            "replay_buffer": self.replay_buffer.state_dict(),
            "rng": rng_state(self.device, self.env),
            "warm": self._warm,
            "progress": run.state_dict(seconds),
            "divergence": self.divergence_counts(),
            "collector": None if self._steps is None else self._steps.carry_state(),
        }

    def divergence_counts(self) -> dict[str, int]:
        """The env's diverged and non-finite steps so far (those of an interrupted call
        included; zeros for an env that does not count them)."""
        counts = getattr(self.env, "divergence_counts", None)
        now = counts() if counts is not None else {"diverged": 0, "non_finite": 0}
        return {key: now[key] + self._divergence_before.get(key, 0) for key in now}

    def report(self) -> dict[str, Any]:
        """The last :meth:`train` call for the run's records
        (:meth:`~iwvi.planning.Planner.report`): the precision of its updates, its diverged
        steps and, with objective checks, the checks and the kept one."""
        return planner_report(
            self.bf16, self.learner.compiled, self.divergence_counts(), self.checks, self.kept_check
        )

    # -- objective checks --------------------------------------------------------------------
    def _check(self, selector: IterateSelector) -> None:
        estimate = self.objective.estimate(self.policy)
        check = ObjectiveCheck(self.transitions, self.updates, estimate.mean, estimate.stderr)
        selector.offer(check, self.warm_start_state)
        self._log_scalars({"objective": check.mean, "objective_stderr": check.stderr})

    def _keep_best(self, selector: IterateSelector | None) -> dict[str, float]:
        """Loads the best checked iterate back (if it is not the current one)."""
        self.checks = [] if selector is None else selector.checks
        self.kept_check = None if selector is None else selector.best
        if selector is None or selector.best is None:
            return {}
        if not selector.last_is_best:
            self.warm_start(selector.snapshot, "warm_optimizer")
        best = selector.best
        self._log_scalars({"objective_kept": best.mean, "kept_transitions": best.transitions})
        return selector.summary()

    # -- one env step and its updates -------------------------------------------------------
    def _collect(self) -> TensorDictBase:
        """One env step: stores its ``B`` transitions and returns them (with the returns)."""
        if self._steps is None:
            self._steps = self._step_collector()
        td = self._steps.step()
        self.replay_buffer.extend(td.select(*self._keys))
        self.transitions += self.num_envs
        return td

    def _step_collector(self, carry: dict[str, Any] | None = None) -> StepCollector:
        """The collector of this call: random actions for what is left of the warm-up, and
        the envs as ``carry`` left them (``None``: fresh episodes)."""
        warmup = self.config.warmup_transitions - self.transitions
        return StepCollector(self.env, self.policy, random_transitions=warmup, carry=carry)

    def update(self, num_updates: int = 1) -> dict[str, torch.Tensor]:
        """Takes ``num_updates`` gradient steps on fresh replay samples (one draw for all),
        in ``update_threads`` threads (:class:`~iwvi.planning.update.SACUpdate`).

        Returns the mean ``loss_actor`` and ``loss_qvalue`` (device tensors, not synced).
        """
        real = self.real, self.config.real_batch if self.real is not None else 0
        losses = self.learner(self.replay_buffer, num_updates, self.update_threads, *real)
        self.updates += num_updates
        return losses

    def _log_scalars(self, scalars: Mapping[str, float]) -> None:
        """Logs ``<log_prefix>/<name>`` at the current transition count."""
        if self.logger is not None:
            for name, value in scalars.items():
                self.logger.log_scalar(f"{self.log_prefix}/{name}", value, step=self.transitions)
