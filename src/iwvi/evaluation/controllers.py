"""Hand-written controllers: a swing-up target policy for the pendulum (Sect. V-A)."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn

__all__ = ["PendulumSwingUp", "pendulum_swing_up_policy"]


class PendulumSwingUp(nn.Module):
    """Energy-pumping swing-up with a PD catch at ``θ = 0`` for the viscous pendulum.

    With ``θ̈ = (3g/2l) sin θ + 3/(m l²) (u − c θ̇)``, the energy ``E = ½θ̇² + (3g/2l) cos θ``
    is ``(3g/2l)`` upright. Far from upright the torque pumps energy towards that level
    (compensating the viscosity it assumes, ``c``); within ``catch_angle`` of ``θ = 0`` a PD
    law holds it there. With ``viscosity=0`` it is the target policy of the paper's
    policy-evaluation experiment: planned for zero viscosity, it swings more weakly than
    expected in viscous tasks.

    Example:
        >>> policy = PendulumSwingUp()
        >>> policy(torch.tensor([[3.1, 0.0]])).shape
        torch.Size([1, 1])
    """

    def __init__(
        self,
        viscosity: float = 0.0,
        max_torque: float = 2.0,
        pump_gain: float = 0.5,
        kp: float = 20.0,
        kd: float = 4.0,
        catch_angle: float = 0.6,
        gravity_term: float = 15.0,
        torque_gain: float = 6.0,
    ) -> None:
        super().__init__()
        self.viscosity, self.max_torque = viscosity, max_torque
        self.pump_gain, self.kp, self.kd, self.catch_angle = pump_gain, kp, kd, catch_angle
        self.gravity_term, self.torque_gain = gravity_term, torque_gain

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        theta, theta_dot = state[..., 0], state[..., 1]
        energy = 0.5 * theta_dot.square() + self.gravity_term * torch.cos(theta)
        pump = self.pump_gain * theta_dot * (self.gravity_term - energy)
        catch = -(self.kp * theta + self.kd * theta_dot) / self.torque_gain
        torque = torch.where(theta.abs() < self.catch_angle, catch, pump)
        torque = torque + self.viscosity * theta_dot
        return torque.clamp(-self.max_torque, self.max_torque).unsqueeze(-1)


def pendulum_swing_up_policy(
    viscosity: float = 0.0, state_key="observation", action_key="action"
) -> TensorDictModule:
    """:class:`PendulumSwingUp` as a TorchRL policy."""
    return TensorDictModule(PendulumSwingUp(viscosity), in_keys=[state_key], out_keys=[action_key])
