"""Soft actor-critic planning in a batched TorchRL env (the simulation BAMDP, or a real one).

The planner collects with TorchRL's ``Collector`` and ``RewardSum`` (a
:class:`~iwvi.planning.collection.StepCollector`; uniform random actions during the warm-up),
stores transitions in a TorchRL replay buffer and takes ``B × utd_ratio`` gradient steps after
every ``env.step`` of a batch-``B`` env, so updates/transitions = ``utd_ratio``.
Targets bootstrap through truncation (the horizon) but not through termination (e.g. the
simulation's divergence), because both update paths read ``("next", "terminated")``.

Two update paths share the networks, the optimiser and ``SoftUpdate``: ``"sacloss"``
(TorchRL's ``SACLoss`` + autograd, the reference) and ``"fused"`` (the default:
:class:`~iwvi.planning.fused.FusedSACGradients` + fused Adam, same losses and gradients).

With an :class:`~iwvi.planning.ObjectiveEstimator`, a phase (one :meth:`SACPlanner.train`
call) checks the objective J of its policy every ``config.check_every`` transitions and at
its end (a warm-started phase checks its starting policy first) and returns the best checked
iterate: its networks and Adam state are loaded back (SPEC §9). The checks use their own
random streams, so the training trajectory is the same with or without them.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import SACLoss, SoftUpdate, ValueEstimators
from torchrl.record.loggers import Logger
from tqdm.auto import tqdm

from iwvi.config.sac import WARM_START_MODES, SACConfig
from iwvi.planning.bookkeeping import (
    IterateSelector,
    ObjectiveCheck,
    RunningSums,
    clone_state,
    finished_episodes,
    finite,
    load_adam_state,
    load_networks,
)
from iwvi.planning.collection import StepCollector
from iwvi.planning.fused import FusedSACGradients, SACBatch, native_bf16
from iwvi.planning.modules import action_bounds, make_sac_modules, resolve_angle_dims
from iwvi.planning.objective import ObjectiveEstimator

__all__ = ["SACPlanner"]

_ACTION = "action"
_ACTOR = "actor_network_params."
_NETWORKS = (_ACTOR, "qvalue_network_params.", "target_qvalue_network_params.")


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
    ) -> None:
        config = config if config is not None else SACConfig()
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

        nets = make_sac_modules(
            env,
            self.obs_keys,
            config.hidden,
            _ACTION,
            resolve_angle_dims(env, config.angle_features, angle_dims),
            config.angle_turns,
        )
        self.features = nets.features
        """The observation features of actor and critics (``None``: the raw observation)."""
        self.loss_module = SACLoss(
            nets.actor.to(self.device),
            nets.qvalue.to(self.device),
            num_qvalue_nets=2,
            loss_function="l2",
            alpha_init=config.alpha,
            fixed_alpha=True,
            action_spec=env.action_spec_unbatched,
        )
        self.loss_module.make_value_estimator(ValueEstimators.TD0, gamma=self.gamma)
        self.target_updater = SoftUpdate(self.loss_module, tau=config.tau)
        fused = config.update == "fused"
        self.optimizer = torch.optim.Adam(
            [
                {
                    "params": list(self.loss_module.actor_network_params.values(True, True)),
                    "lr": config.actor_lr,
                },
                {
                    "params": list(self.loss_module.qvalue_network_params.values(True, True)),
                    "lr": config.critic_lr,
                },
            ],
            fused=fused,
        )
        self.bf16 = fused and (native_bf16(self.device) if config.bf16 is None else config.bf16)
        """whether the update runs its hidden layers in bfloat16 (``config.bf16`` resolved)"""
        low, high = action_bounds(env.action_spec)
        make_fused = FusedSACGradients.from_sac_loss
        self._fused = (
            make_fused(self.loss_module, low, high, self.gamma, self.bf16) if fused else None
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
        self.transitions = 0
        self.updates = 0
        self._steps: StepCollector | None = None
        self._warm = False
        self.checks: list[ObjectiveCheck] = []
        """The objective checks of the last :meth:`train` call (empty without checks)."""
        self.kept_check: ObjectiveCheck | None = None
        """The check of the iterate the last :meth:`train` call returned (``None``: the
        last iterate, unchecked)."""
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
            if key.startswith(_NETWORKS)
        }

    def load_policy_state(self, state: Mapping[str, Any]) -> None:
        """Copies a :meth:`policy_state` into this planner's networks (in place)."""
        load_networks(self.loss_module, state, _NETWORKS)
        self._warm = True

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
        full = set(state) == {"policy", "optimizer"}
        policy = state["policy"] if full else state
        if mode == "warm":
            load_networks(self.loss_module, policy, _NETWORKS)
        elif mode == "cold_critic":
            actor = {k: v for k, v in policy.items() if k.startswith(_ACTOR)}
            load_networks(self.loss_module, actor, _ACTOR)
        elif mode == "warm_optimizer":
            if not full:
                raise ValueError(
                    "warm_start='warm_optimizer' needs a warm_start_state() "
                    "({'policy', 'optimizer'}); got a policy state without the optimizer"
                )
            load_networks(self.loss_module, policy, _NETWORKS)
            load_adam_state(self.optimizer, state["optimizer"])
        else:
            raise ValueError(f"warm_start={mode!r}; expected one of {WARM_START_MODES}")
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
        self, total_transitions: int | None = None, progress: bool = True
    ) -> dict[str, float]:
        """Collects ``total_transitions`` more transitions (default: the config's) and learns.

        Returns:
            ``transitions`` and ``updates`` (totals so far), and the means over this call
            of ``episode_return`` (finished episodes; NaN if none), ``reward``, ``loss_actor``
            and ``loss_qvalue`` (NaN before the first update). With objective checks also
            ``objective`` and ``objective_stderr`` (J of the returned iterate),
            ``objective_last`` (J of the last iterate), ``objective_checks`` (how many) and
            ``kept_transitions`` (when the returned iterate was checked); the checks are in
            :attr:`checks`, the kept one in :attr:`kept_check`.
        """
        total = self.config.total_transitions if total_transitions is None else total_transitions
        if total <= 0:
            raise ValueError(f"total_transitions={total}; expected > 0")
        stop = self.transitions + total
        sums = RunningSums(self.device)
        window = RunningSums(self.device)
        next_log = self.transitions + self.config.log_interval
        every = self.config.check_every if self.objective is not None else None
        selector = IterateSelector() if every else None
        checked_updates = self.updates
        if selector is not None and (self._warm or self.transitions > 0):
            self._check(selector)  # a warm-started phase: its starting policy is a check
        next_check = self.transitions + (every or 0)
        start, desc = time.perf_counter(), self.log_prefix
        with tqdm(total=total, disable=not progress, desc=desc, unit="tr", mininterval=2.0) as bar:
            while self.transitions < stop:
                warmup = self.transitions < self.config.warmup_transitions
                td = self._collect()  # random actions while warmup
                ready = len(self.replay_buffer) >= self.config.batch_size
                learn = ready and not warmup
                losses = self.update(self.num_envs * self.config.utd_ratio) if learn else {}
                finished = finished_episodes(td, StepCollector.return_key)
                for acc in (sums, window):
                    acc.add_step(td, finished, losses)
                bar.update(self.num_envs)
                if selector is not None and self.transitions >= next_check:
                    next_check += every
                    if self.updates > checked_updates:
                        self._check(selector)
                        checked_updates = self.updates
                if self.transitions >= next_log:
                    scalars = window.means()
                    self._log(scalars, time.perf_counter() - start)
                    if selector is not None and selector.checks:
                        scalars["objective"] = selector.checks[-1].mean
                    bar.set_postfix({k: f"{v:.3g}" for k, v in finite(scalars).items()})
                    window = RunningSums(self.device)
                    next_log += self.config.log_interval
        stats = {"transitions": self.transitions, "updates": self.updates, **sums.means()}
        if selector is not None and self.updates > checked_updates:
            self._check(selector)
        return {**stats, **self._keep_best(selector)}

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
        return {
            "objective": best.mean,
            "objective_stderr": best.stderr,
            "objective_last": selector.checks[-1].mean,
            "objective_checks": len(selector.checks),
            "kept_transitions": best.transitions,
        }

    # -- one env step and its updates -------------------------------------------------------
    def _collect(self) -> TensorDictBase:
        """One env step: stores its ``B`` transitions and returns them (with the returns)."""
        if self._steps is None:
            warmup = self.config.warmup_transitions - self.transitions
            self._steps = StepCollector(self.env, self.policy, random_transitions=warmup)
        td = self._steps.step()
        self.replay_buffer.extend(td.select(*self._keys))
        self.transitions += self.num_envs
        return td

    def update(self, num_updates: int = 1) -> dict[str, torch.Tensor]:
        """Takes ``num_updates`` gradient steps on fresh replay samples (one draw for all).

        Returns the mean ``loss_actor`` and ``loss_qvalue`` (device tensors, not synced).
        """
        bs = self.config.batch_size
        batch = self.replay_buffer.sample(num_updates * bs).reshape(num_updates, bs)
        if self._fused is not None:
            batches = SACBatch.from_tensordict(batch, self.obs_keys, _ACTION)
            if self.features is not None:
                batches = batches._replace(
                    obs=self.features(batches.obs), next_obs=self.features(batches.next_obs)
                )
        total: dict[str, torch.Tensor] = {}
        for i in range(num_updates):
            if self._fused is not None:
                losses = self._fused(SACBatch(*(x[i] for x in batches)))
            else:
                losses = self._sacloss_backward(batch[i])
            self.optimizer.step()
            self.target_updater.step()
            for key, value in losses.items():
                total[key] = total[key] + value if key in total else value
        self.updates += num_updates
        return {key: value / num_updates for key, value in total.items()}

    def _sacloss_backward(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        self.optimizer.zero_grad()
        out = self.loss_module(batch)
        (out["loss_actor"] + out["loss_qvalue"]).backward()
        return {
            "loss_actor": out["loss_actor"].detach(),
            "loss_qvalue": out["loss_qvalue"].detach(),
        }

    def _log(self, scalars: dict[str, float], elapsed: float) -> None:
        self._log_scalars({**finite(scalars), "updates": self.updates, "seconds": elapsed})

    def _log_scalars(self, scalars: Mapping[str, float]) -> None:
        """Logs ``<log_prefix>/<name>`` at the current transition count."""
        if self.logger is not None:
            for name, value in scalars.items():
                self.logger.log_scalar(f"{self.log_prefix}/{name}", value, step=self.transitions)
