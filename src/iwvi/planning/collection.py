"""The planner's collection: TorchRL's ``Collector`` yielding one env step at a time, with
the tensordict the next step starts from kept, so that a checkpoint can carry it.

``python -m benchmarks.bench_collector`` measures it against a hand loop (policy,
``env.step_and_maybe_reset``, returns summed by hand): about 2 ms more per step of 8
simulation envs on the 2-core CPU without AMX, ≈ 1% of a planning iteration (the step and
its 8 fused SAC updates), so the planner uses it (a hand loop would stay only above 5%).
"""

from __future__ import annotations

import weakref
from typing import Any

from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase, RewardSum, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = ["CarryingEnv", "StepCollector"]


class CarryingEnv(TransformedEnv):
    """A ``TransformedEnv`` that keeps what its last ``step_and_maybe_reset`` (or ``reset``)
    handed on: the tensordict the next step starts from, after the resets of the episodes
    that ended (:attr:`carry`). Built with ``start``, its first ``reset`` returns ``start``
    instead of resetting, so a collector built on it continues where ``start`` was taken.
    """

    def __init__(self, env: EnvBase, transform, start: TensorDictBase | None = None) -> None:
        super().__init__(env, transform)
        self.start = start
        self.carry: TensorDictBase | None = None

    def reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        if self.start is not None:
            out, self.start = self.start.clone(), None
        else:
            out = super().reset(tensordict, **kwargs)
        self.carry = out
        return out

    def step_and_maybe_reset(
        self, tensordict: TensorDictBase
    ) -> tuple[TensorDictBase, TensorDictBase]:
        tensordict, self.carry = super().step_and_maybe_reset(tensordict)
        return tensordict, self.carry


class StepCollector:
    """Batches of one env step (``B`` transitions, ``[B]``) from a ``Collector`` on the env
    wrapped in ``RewardSum`` (the running return, at :attr:`return_key`).

    The policy explores (``ExplorationType.RANDOM``) after ``random_transitions`` transitions
    of uniform random actions (``init_random_frames``, rounded up to whole steps). The env
    counts its own steps and truncates at its horizon (no ``StepCounter``). No device
    arguments (a ``storing_device`` casts and synchronises every step), no trajectory ids
    (their update tests ``done.any()`` on the host every step), and the env is never closed
    by the collector (:meth:`close`, or when this object is collected).

    Args:
        env: a TorchRL env with ``batch_size == [B]``.
        policy: the acting policy (its parameters are used in place, not copied).
        random_transitions: uniform random transitions before the policy acts.
        carry: a :meth:`carry_state` to continue from (the envs' states, the running
            returns, the episodes' step counts), instead of resetting every env.

    Example:
        >>> from torchrl.collectors import RandomPolicy
        >>> from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
        >>> env = TaskFamilyEnv(ViscousPendulum(), batch_size=[4])
        >>> steps = StepCollector(env, RandomPolicy(env.action_spec), random_transitions=8)
        >>> td = steps.step()
        >>> td.shape, td[StepCollector.return_key].shape
        (torch.Size([4]), torch.Size([4, 1]))
        >>> steps.close()
    """

    return_key = ("next", "episode_reward")
    """Where a step's running episode return is (``RewardSum``'s default key)."""

    def __init__(
        self,
        env: EnvBase,
        policy: TensorDictModuleBase,
        random_transitions: int = 0,
        carry: dict[str, Any] | None = None,
    ) -> None:
        num_envs = env.batch_size.numel()
        random_frames = -(-max(random_transitions, 0) // num_envs) * num_envs
        start = None
        if carry is not None:
            start = TensorDict(carry, batch_size=env.batch_size, device=env.device)
        self.env = CarryingEnv(env, RewardSum(), start)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            # the collector tries the policy once: no draw from the exploration stream
            collector = Collector(
                self.env,
                policy,
                frames_per_batch=num_envs,
                total_frames=-1,
                init_random_frames=random_frames,
                exploration_type=ExplorationType.RANDOM,
                track_traj_ids=False,
                auto_register_policy_transforms=False,
            )
        self._batches = iter(collector)
        self._stop = weakref.finalize(self, collector.shutdown, close_env=False)

    def step(self) -> TensorDictBase:
        """The next env step's transitions (with ``("next", "episode_reward")``)."""
        return next(self._batches).reshape(-1)

    def carry_state(self) -> dict[str, Any]:
        """A copy of what the next step starts from, as nested dicts of tensors (what a
        checkpoint holds; ``StepCollector(..., carry=...)`` continues from it)."""
        return self.env.carry.clone().to_dict()

    def close(self) -> None:
        """Stops the collector (the env stays open)."""
        self._stop()
