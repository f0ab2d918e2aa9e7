"""The viscous pendulum swing-up family (the paper's appendix, experiment settings)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from iwvi.tasks.base import TaskFamily
from iwvi.tasks.laws import UniformBox

__all__ = ["ViscousPendulum", "upright_reward"]


def upright_reward(angle: torch.Tensor) -> torch.Tensor:
    """``-(1 - exp(-angle² / 2))``: 0 when upright, -1 far from it (angle never wrapped)."""
    return torch.expm1(-0.5 * angle.square())


class ViscousPendulum(TaskFamily):
    """Pendulum with a per-task viscosity ``c``; state ``(θ, θ̇)`` with ``θ = 0`` upright.

    Semi-implicit Euler with ``dt = 0.1``, ``g = 10``, ``l = 1``, ``m = 0.5``::

        θ̇' = θ̇ + (-(3g/2l) sin(θ + π) + 3/(m l²) (-c θ̇ + u)) dt
        θ'  = θ + θ̇' dt,   then θ̇' is clipped to [-max_speed, max_speed]

    Args:
        viscosity_range: ``(low, high)`` of the uniform law of ``c`` (paper: ``(0, 0.3)``).
        init_center: centre of the uniform initial-state box (paper: ``(π, 0)``).
        init_half_width: half widths of that box (paper: ``(0.75π, 5)``).

    Example:
        >>> family = ViscousPendulum()
        >>> s = family.sample_initial_state((4,))
        >>> c = family.sample_params((4,))
        >>> family.step(s, torch.zeros(4, 1), c).shape
        torch.Size([4, 2])
    """

    name = "pendulum"
    state_names = ("angle", "angular_velocity")
    angle_dims = (0,)
    action_names = ("torque",)
    param_names = ("viscosity",)
    horizon = 200
    rest_state = (math.pi, 0.0)  # hanging, still

    def __init__(
        self,
        viscosity_range: Sequence[float] = (0.0, 0.3),
        init_center: Sequence[float] = (math.pi, 0.0),
        init_half_width: Sequence[float] = (0.75 * math.pi, 5.0),
        max_torque: float = 2.0,
        dt: float = 0.1,
        gravity: float = 10.0,
        length: float = 1.0,
        mass: float = 0.5,
        max_speed: float = 20.0,
    ) -> None:
        super().__init__(
            [-max_torque],
            [max_torque],
            UniformBox(*zip(viscosity_range, strict=True), names=self.param_names),
        )
        center = torch.as_tensor(init_center, dtype=torch.float32)
        half = torch.as_tensor(init_half_width, dtype=torch.float32)
        self.initial_box = UniformBox(center - half, center + half, names=self.state_names)
        self.dt, self.gravity, self.length, self.mass = dt, gravity, length, mass
        self.max_speed = max_speed

    def sample_initial_state(self, batch_shape, generator=None, device=None) -> torch.Tensor:
        return self.initial_box.sample(batch_shape, generator, device)

    def dynamics(self, state, action, params) -> torch.Tensor:
        theta, theta_dot = state.unbind(-1)
        viscosity, torque = params[..., 0], action[..., 0]
        g, l, m, dt = self.gravity, self.length, self.mass, self.dt
        accel = -1.5 * g / l * torch.sin(theta + math.pi) + 3.0 / (m * l * l) * (
            torque - viscosity * theta_dot
        )
        theta_dot_next = theta_dot + accel * dt
        theta_next = theta + theta_dot_next * dt
        theta_dot_next = theta_dot_next.clamp(-self.max_speed, self.max_speed)
        return torch.stack((theta_next, theta_dot_next), dim=-1)

    def reward(self, state, action) -> torch.Tensor:
        return upright_reward(state[..., 0])
