"""The cart-pole swing-up family with per-task pole mass and length (the paper's appendix)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from iwvi.tasks.base import TaskFamily
from iwvi.tasks.laws import UniformBox
from iwvi.tasks.pendulum import upright_reward

__all__ = ["CartpoleSwingUp"]

_INITIAL_LAWS = ("paper", "ref", "authors")
_REWARD_STATES = ("pre", "post")


class CartpoleSwingUp(TaskFamily):
    """Cart-pole swing-up; state ``(x, ẋ, θ, θ̇)``, ``θ = 0`` upright, no termination.

    The gym cart-pole equations with ``τ = 0.05``, ``g = 9.8``, cart mass 1, integrated by
    semi-implicit Euler. ``length`` is the half pole length. The force is clipped to
    ``[-max_force, max_force]``.

    Args:
        pole_mass_range: uniform law of the pole mass (paper ``(0.05, 0.3)``).
        pole_length_range: uniform law of the half pole length (paper ``(0.4, 0.5)``;
            the authors' code uses ``(0.3, 0.4)``).
        initial_law: ``"paper"`` — ``θ ~ U[-π, π]``, other dims ``U[-0.5, 0.5]``;
            ``"ref"`` — ``x, ẋ, θ̇ ~ N(0, 0.5²)`` and ``θ ~ U[0, 2π)``; ``"authors"`` — the
            ``"ref"`` law with ``N(0, 0.25)`` noise added to the initial angle (the authors'
            environment, ``task=cartpole variant=authors``).
        reward_state: ``"pre"`` (the paper's convention: the upright reward of the pre-step
            state) or ``"post"`` (of the post-step state, the authors' environment).

    Example:
        >>> family = CartpoleSwingUp()
        >>> s = family.sample_initial_state((3,))
        >>> family.step(s, torch.ones(3, 1), family.sample_params((3,))).shape
        torch.Size([3, 4])
    """

    name = "cartpole"
    state_names = ("position", "velocity", "angle", "angular_velocity")
    angle_dims = (2,)
    action_names = ("force",)
    param_names = ("pole_mass", "pole_length")
    horizon = 200
    rest_state = (0.0, 0.0, math.pi, 0.0)  # the pole hanging, everything still

    def __init__(
        self,
        pole_mass_range: Sequence[float] = (0.05, 0.3),
        pole_length_range: Sequence[float] = (0.4, 0.5),
        initial_law: str = "paper",
        max_force: float = 10.0,
        tau: float = 0.05,
        gravity: float = 9.8,
        cart_mass: float = 1.0,
        reward_state: str = "pre",
    ) -> None:
        box = UniformBox(
            *zip(pole_mass_range, pole_length_range, strict=True), names=self.param_names
        )
        super().__init__([-max_force], [max_force], box)
        if initial_law not in _INITIAL_LAWS:
            raise ValueError(f"initial_law={initial_law!r}; expected one of {_INITIAL_LAWS}")
        if reward_state not in _REWARD_STATES:
            raise ValueError(f"reward_state={reward_state!r}; expected one of {_REWARD_STATES}")
        self.reward_state = reward_state
        self.initial_law = initial_law
        self.tau, self.gravity, self.cart_mass = tau, gravity, cart_mass

    def sample_initial_state(self, batch_shape, generator=None, device=None) -> torch.Tensor:
        shape = (*batch_shape, 4)
        dev = generator.device if generator is not None else device
        if self.initial_law == "paper":
            u = torch.rand(shape, generator=generator, device=dev)
            scale = torch.tensor([1.0, 1.0, 2.0 * math.pi, 1.0], device=u.device)
            return (u - 0.5) * scale
        state = 0.5 * torch.randn(shape, generator=generator, device=dev)
        angle = 2.0 * math.pi * torch.rand(batch_shape, generator=generator, device=dev)
        if self.initial_law == "authors":
            angle = angle + 0.5 * torch.randn(batch_shape, generator=generator, device=dev)
        return torch.cat((state[..., :2], angle.unsqueeze(-1), state[..., 3:]), dim=-1)

    def dynamics(self, state, action, params) -> torch.Tensor:
        x, x_dot, theta, theta_dot = state.unbind(-1)
        force = action[..., 0]
        pole_mass, half_length = params.unbind(-1)
        total_mass = self.cart_mass + pole_mass
        sin, cos = torch.sin(theta), torch.cos(theta)
        temp = (force + pole_mass * half_length * theta_dot.square() * sin) / total_mass
        theta_acc = (self.gravity * sin - cos * temp) / (
            half_length * (4.0 / 3.0 - pole_mass * cos.square() / total_mass)
        )
        x_acc = temp - pole_mass * half_length * theta_acc * cos / total_mass
        x_dot_next = x_dot + self.tau * x_acc
        theta_dot_next = theta_dot + self.tau * theta_acc
        x_next = x + self.tau * x_dot_next
        theta_next = theta + self.tau * theta_dot_next
        return torch.stack((x_next, x_dot_next, theta_next, theta_dot_next), dim=-1)

    def reward(self, state, action) -> torch.Tensor:
        return upright_reward(state[..., 2])

    def transition_reward(self, state, action, next_state) -> torch.Tensor:
        return self.reward(next_state if self.reward_state == "post" else state, action)
