"""Geometric stopping: episodes that end with probability 1 − γ at every step."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import Transform

__all__ = ["GeometricStopping"]


class GeometricStopping(Transform):
    """Truncates each sub-env's episode with probability ``1 − gamma`` after every step.

    The states visited before the stop are then samples of the discounted state-action
    occupancy ``d^π(s, a) = (1 − γ) Σ_t γ^t Pr(s_t = s, a_t = a)``, which is how the
    simulated data of Algorithm 3 are drawn. It only touches ``truncated`` and ``done``, so
    ``env.rollout(..., break_when_any_done=False)`` resets the stopped envs.

    Args:
        gamma: the continuation probability per step.
        generator: random source (seed it for repeatable data).

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
        >>> env = TransformedEnv(TaskFamilyEnv(ViscousPendulum(), [1000]), GeometricStopping(0.9))
        >>> done = env.rollout(10, break_when_any_done=False)["next", "done"]
        >>> 0.05 < done.float().mean().item() < 0.15
        True
    """

    def __init__(self, gamma: float, generator: torch.Generator | None = None) -> None:
        if not 0 < gamma <= 1:
            raise ValueError(f"gamma={gamma}; expected 0 < gamma <= 1")
        super().__init__(in_keys=[], out_keys=[])
        self.gamma = gamma
        self.generator = generator

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        done = next_tensordict["done"]
        u = torch.rand(done.shape, generator=self.generator, device=done.device)
        stop = u >= self.gamma
        next_tensordict["truncated"] = next_tensordict["truncated"] | (
            stop & ~next_tensordict["terminated"]
        )
        next_tensordict["done"] = done | stop
        return next_tensordict
