"""HalfCheetah with a per-task body-mass scale and joint-damping scale."""

from __future__ import annotations

from collections.abc import Sequence

import torch

from iwvi.tasks.laws import LogUniform
from iwvi.tasks.mujoco.family import FieldScale, MujocoFamily

__all__ = ["HalfCheetahMassDamping"]


class HalfCheetahMassDamping(MujocoFamily):
    """HalfCheetah-v5's model (read from the installed gymnasium) whose every body mass is
    multiplied by ``mass_scale`` and every joint damping by ``damping_scale``, each drawn
    log-uniformly per task; 200-step episodes of 5 substeps (dt = 0.05 s).

    The state is gymnasium's observation, ``(qpos without the root's x, qvel)`` (17 dims),
    and the initial law is gymnasium's reset: ``qpos0 + U(±0.1)`` and ``0.1 · N(0, 1)``
    velocities. The reward, on the pre-step state, is the root's forward velocity minus
    ``ctrl_cost_weight · ‖a‖²`` (gymnasium pays the mean velocity over the step instead:
    docs/deviations.md, "Task families").

    Example:
        >>> family = HalfCheetahMassDamping()
        >>> family.param_names, family.state_dim, family.action_dim
        (('mass_scale', 'damping_scale'), 17, 6)
        >>> s = family.sample_initial_state((2,), torch.Generator().manual_seed(0))
        >>> family.reward(s, torch.zeros(2, 6)).shape
        torch.Size([2])
    """

    def __init__(
        self,
        mass_range: Sequence[float] = (0.5, 2.0),
        damping_range: Sequence[float] = (0.5, 2.0),
        ctrl_cost_weight: float = 0.1,
        horizon: int = 200,
        model: str = "HalfCheetah-v5",
    ) -> None:
        law = LogUniform(
            [mass_range[0], damping_range[0]],
            [mass_range[1], damping_range[1]],
            names=["mass_scale", "damping_scale"],
        )
        scales = {"mass_scale": FieldScale("body_mass"), "damping_scale": FieldScale("dof_damping")}
        super().__init__(
            model, law, scales, exclude_qpos=["rootx"], horizon=horizon, name="halfcheetah"
        )
        self.ctrl_cost_weight = float(ctrl_cost_weight)
        self.velocity_index = self.state_names.index("rootx_vel")

    def reward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        forward = state[..., self.velocity_index]
        return forward - self.ctrl_cost_weight * action.pow(2).sum(-1)
