"""The task-family interface: what a family of MDPs sharing spaces and reward must provide.

A task family is the "real BAMDP" of the paper: every episode draws a parameter vector
(viscosity, pole mass, ...) and the dynamics depend on it. Everything is batched torch: one
call steps ``B`` states under ``B`` different parameter vectors.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence

import torch

from iwvi.tasks.laws import ParamLaw, UniformBox

__all__ = ["TaskFamily", "UniformBox"]


class TaskFamily(abc.ABC):
    """Abstract family of MDPs that differ only in a parameter vector.

    Subclasses set the class attributes and implement :meth:`dynamics`,
    :meth:`reward` and :meth:`sample_initial_state`. All methods are batched over any
    leading dimensions and must not synchronise with the host.

    Attributes:
        name: short identifier (``"pendulum"``).
        state_names / action_names / param_names: names of each dimension.
        angle_dims: state dims that are angles (never wrapped in the state; a model may see
            them as ``(sin, cos)``, ``ModelConfig.angle_features``).
        rest_state: a fixed state an episode may start from (``ratio.first_start=rest``).
        horizon: episode length in steps.
        params: the law of the task parameters, any :class:`~iwvi.tasks.laws.ParamLaw`
            (a box, a log-uniform range, a discrete set, random signs, or several side by
            side); :meth:`sample_params` draws from it and ``repr`` shows it.
    """

    name: str
    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    param_names: tuple[str, ...]
    angle_dims: tuple[int, ...] = ()
    horizon: int = 200
    rest_state: tuple[float, ...] | None = None
    """a fixed state to start an episode from (the pendulum hanging still), or ``None``"""

    def __init__(self, action_low: Sequence[float], action_high: Sequence[float], params: ParamLaw):
        self.action_low = torch.as_tensor(action_low, dtype=torch.float32)
        self.action_high = torch.as_tensor(action_high, dtype=torch.float32)
        if not isinstance(params, ParamLaw):
            raise TypeError(
                f"{type(self).__name__}: params={params!r}; expected a ParamLaw of "
                "iwvi.tasks.laws (UniformBox, LogUniform, DiscreteChoice, RandomSign, ...)"
            )
        if params.dim != len(self.param_names):
            raise ValueError(
                f"{type(self).__name__}: parameter law has {params.dim} dims, "
                f"expected {len(self.param_names)} ({', '.join(self.param_names)})"
            )
        self.params = params

    # -- sizes -------------------------------------------------------------------------
    @property
    def state_dim(self) -> int:
        return len(self.state_names)

    @property
    def action_dim(self) -> int:
        return len(self.action_names)

    @property
    def param_dim(self) -> int:
        return len(self.param_names)

    # -- sampling ----------------------------------------------------------------------
    def sample_params(
        self,
        batch_shape: Sequence[int],
        generator: torch.Generator | None = None,
        device: torch.device | str | None = None,
    ) -> torch.Tensor:
        """Draws task parameters, shape ``[*batch_shape, param_dim]``."""
        return self.params.sample(batch_shape, generator, device)

    @abc.abstractmethod
    def sample_initial_state(
        self,
        batch_shape: Sequence[int],
        generator: torch.Generator | None = None,
        device: torch.device | str | None = None,
    ) -> torch.Tensor:
        """Draws initial states, shape ``[*batch_shape, state_dim]``."""

    # -- dynamics ----------------------------------------------------------------------
    def clip_action(self, action: torch.Tensor) -> torch.Tensor:
        low, high = self.action_low.to(action), self.action_high.to(action)
        return torch.maximum(torch.minimum(action, high), low)

    @abc.abstractmethod
    def dynamics(
        self, state: torch.Tensor, action: torch.Tensor, params: torch.Tensor
    ) -> torch.Tensor:
        """Next state for an already clipped action (batched over leading dims)."""

    def step(self, state: torch.Tensor, action: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
        """Clips the action to its bounds and returns the next state."""
        return self.dynamics(state, self.clip_action(action), params)

    @abc.abstractmethod
    def reward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Known reward of the family on the pre-step state, shape ``[*batch]``."""

    def transition_reward(
        self, state: torch.Tensor, action: torch.Tensor, next_state: torch.Tensor
    ) -> torch.Tensor:
        """The reward of the transition ``(s, a, s')`` that every env pays (the real and the
        simulated BAMDP alike): :meth:`reward` on the pre-step state unless a family pays on
        the post-step state (the authors' cart-pole)."""
        return self.reward(state, action)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(params={self.params!r}, horizon={self.horizon})"
