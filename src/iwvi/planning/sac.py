"""Soft actor-critic planning in a batched TorchRL env (the simulation BAMDP, or a real one).

The planner collects with the current stochastic policy (uniform random actions during the
warm-up), stores transitions in a TorchRL replay buffer and takes ``B × utd_ratio`` gradient
steps after every ``env.step`` of a batch-``B`` env, so updates/transitions = ``utd_ratio``.
Targets bootstrap through truncation (the horizon) but not through termination (e.g. the
simulation's divergence), because both update paths read ``("next", "terminated")``.

Two update paths share the networks, the optimiser and ``SoftUpdate``: ``"sacloss"``
(TorchRL's ``SACLoss`` + autograd, the reference) and ``"fused"`` (the default:
:class:`~iwvi.planning.fused.FusedSACGradients` + fused Adam, same losses and gradients).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import SACLoss, SoftUpdate, ValueEstimators
from torchrl.record.loggers import Logger
from tqdm.auto import tqdm

from iwvi.planning.config import SACConfig
from iwvi.planning.fused import FusedSACGradients, SACBatch, native_bf16
from iwvi.planning.modules import make_sac_modules

__all__ = ["SACPlanner"]

_ACTION = "action"
_NETWORKS = ("actor_network_params.", "qvalue_network_params.", "target_qvalue_network_params.")


class SACPlanner:
    """SAC with TorchRL pieces (``SACLoss``, ``SoftUpdate``, replay buffer) on a batched env.

    Args:
        env: a TorchRL env with ``batch_size == [B]`` and a bounded action spec.
        config: hyperparameters; ``config.seed`` seeds torch's global RNG and the env here.
        obs_keys: observation entries the policy and critics read (concatenated).
        logger: optional TorchRL logger for losses, rewards and episode returns.
        init_state: a :meth:`policy_state` to warm-start the actor and critics from.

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
    ) -> None:
        config = config if config is not None else SACConfig()
        if env.batch_dims != 1:
            raise ValueError(f"env.batch_size={list(env.batch_size)}; expected [B] (one dim)")
        if config.num_envs is not None and env.batch_size[0] != config.num_envs:
            raise ValueError(
                f"env.batch_size={list(env.batch_size)} but config.num_envs={config.num_envs}"
            )
        self.env, self.config, self.logger = env, config, logger
        self.obs_keys = list(obs_keys)
        self.num_envs = env.batch_size[0]
        self.device = torch.device(config.device)
        if env.device is not None and torch.device(env.device) != self.device:
            raise ValueError(f"env.device={env.device} but config.device={config.device!r}")
        torch.manual_seed(config.seed)
        env.set_seed(config.seed)

        nets = make_sac_modules(env, self.obs_keys, config.hidden, _ACTION)
        self.loss_module = SACLoss(
            nets.actor.to(self.device),
            nets.qvalue.to(self.device),
            num_qvalue_nets=2,
            loss_function="l2",
            alpha_init=config.alpha,
            fixed_alpha=True,
            action_spec=env.action_spec_unbatched,
        )
        self.loss_module.make_value_estimator(ValueEstimators.TD0, gamma=config.gamma)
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
        self._fused = (
            FusedSACGradients(self.loss_module, config.gamma, self.bf16) if fused else None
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
        self._td: TensorDictBase | None = None
        self._episode_return = torch.zeros(self.num_envs, device=self.device)
        if init_state is not None:
            self.load_policy_state(init_state)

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
        own = self.loss_module.state_dict()
        expected = {key for key in own if key.startswith(_NETWORKS)}
        if set(state) != expected:
            missing, unexpected = sorted(expected - set(state)), sorted(set(state) - expected)
            raise KeyError(f"policy state mismatch: missing {missing}, unexpected {unexpected}")
        self.loss_module.load_state_dict({**own, **state})

    def state_dict(self) -> dict[str, Any]:
        """Networks, optimisers and counters (the replay buffer is not included)."""
        return {
            "networks": self.loss_module.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "transitions": self.transitions,
            "updates": self.updates,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restores a :meth:`state_dict` checkpoint."""
        self.loss_module.load_state_dict(state["networks"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.transitions, self.updates = int(state["transitions"]), int(state["updates"])

    def train(
        self, total_transitions: int | None = None, progress: bool = True
    ) -> dict[str, float]:
        """Collects ``total_transitions`` more transitions (default: the config's) and learns.

        Returns:
            ``transitions`` and ``updates`` (totals so far), and the means over this call
            of ``episode_return`` (finished episodes; NaN if none), ``reward``, ``loss_actor``
            and ``loss_qvalue`` (NaN before the first update).
        """
        total = self.config.total_transitions if total_transitions is None else total_transitions
        if total <= 0:
            raise ValueError(f"total_transitions={total}; expected > 0")
        stop = self.transitions + total
        sums = _Sums(self.device)
        window = _Sums(self.device)
        next_log = self.transitions + self.config.log_interval
        start = time.perf_counter()
        with tqdm(total=total, disable=not progress, desc="SAC", unit="tr", mininterval=2.0) as bar:
            while self.transitions < stop:
                warmup = self.transitions < self.config.warmup_transitions
                td = self._collect(random_actions=warmup)
                ready = len(self.replay_buffer) >= self.config.batch_size
                learn = ready and not warmup
                losses = self.update(self.num_envs * self.config.utd_ratio) if learn else {}
                finished = self._finished(td)
                for acc in (sums, window):
                    acc.add_step(td, finished, losses)
                bar.update(self.num_envs)
                if self.transitions >= next_log:
                    scalars = window.means()
                    self._log(scalars, time.perf_counter() - start)
                    bar.set_postfix({k: f"{v:.3g}" for k, v in scalars.items()})
                    window = _Sums(self.device)
                    next_log += self.config.log_interval
        return {"transitions": self.transitions, "updates": self.updates, **sums.means()}

    # -- one env step and its updates -------------------------------------------------------
    @torch.no_grad()
    def _collect(self, random_actions: bool) -> TensorDictBase:
        td = self._td if self._td is not None else self.env.reset()
        if random_actions:
            td = self.env.rand_action(td)
        else:
            with set_exploration_type(ExplorationType.RANDOM):
                td = self.policy(td)
        td, self._td = self.env.step_and_maybe_reset(td)
        transitions = td.select(*self._keys)
        self.replay_buffer.extend(transitions)
        self.transitions += self.num_envs
        return transitions

    def _finished(self, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        """Sum and count of the returns of the episodes that ended at this step."""
        self._episode_return += td.get(("next", "reward")).squeeze(-1)
        done = td.get(("next", "done")).squeeze(-1)
        finished = (self._episode_return * done).sum(), done.sum()
        self._episode_return.masked_fill_(done, 0.0)
        return finished

    def update(self, num_updates: int = 1) -> dict[str, torch.Tensor]:
        """Takes ``num_updates`` gradient steps on fresh replay samples (one draw for all).

        Returns the mean ``loss_actor`` and ``loss_qvalue`` (device tensors, not synced).
        """
        bs = self.config.batch_size
        batch = self.replay_buffer.sample(num_updates * bs).reshape(num_updates, bs)
        if self._fused is not None:
            batches = SACBatch.from_tensordict(batch, self.obs_keys, _ACTION)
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
        if self.logger is None:
            return
        for name, value in scalars.items():
            if math.isfinite(value):
                self.logger.log_scalar(f"sac/{name}", value, step=self.transitions)
        self.logger.log_scalar("sac/updates", self.updates, step=self.transitions)
        self.logger.log_scalar("sac/seconds", elapsed, step=self.transitions)


class _Sums:
    """Device-side running sums of the logged quantities (synchronised only by :meth:`means`)."""

    def __init__(self, device: torch.device) -> None:
        zero = torch.zeros((), device=device)
        self.reward, self.steps = zero.clone(), 0
        self.returns, self.episodes = zero.clone(), zero.clone()
        self.losses: dict[str, torch.Tensor] = {}
        self.updates = 0

    def add_step(
        self,
        td: TensorDictBase,
        finished: tuple[torch.Tensor, torch.Tensor],
        losses: Mapping[str, torch.Tensor],
    ) -> None:
        self.reward += td.get(("next", "reward")).mean().to(self.reward.device)
        self.steps += 1
        self.returns += finished[0].to(self.returns.device)
        self.episodes += finished[1].to(self.episodes.device)
        for key, value in losses.items():
            self.losses[key] = self.losses.get(key, 0.0) + value
        self.updates += bool(losses)

    def means(self) -> dict[str, float]:
        nan = float("nan")
        episodes = self.episodes.item()
        out = {
            "reward": self.reward.item() / max(self.steps, 1),
            "episode_return": self.returns.item() / episodes if episodes else nan,
        }
        for key in ("loss_actor", "loss_qvalue"):
            value = self.losses.get(key)
            out[key] = value.item() / self.updates if value is not None else nan
        return out
