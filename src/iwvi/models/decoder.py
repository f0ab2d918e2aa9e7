"""The latent-conditioned Gaussian dynamics decoder P̂_θ(Δs | s, a, z) (eqs. 3 and 11)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from iwvi.models.nets import Affine, AngleFeatures

__all__ = ["GaussianDynamicsNet", "LatentDynamicsDecoder", "gaussian_log_prob"]

LOG_2PI = math.log(2 * math.pi)


def gaussian_log_prob(x: torch.Tensor, loc: torch.Tensor, log_var: torch.Tensor) -> torch.Tensor:
    """Log density of a diagonal Gaussian, summed over the last dim."""
    return -0.5 * ((x - loc).square() * torch.exp(-log_var) + log_var + LOG_2PI).sum(-1)


class GaussianDynamicsNet(nn.Module):
    """``(s, a, z) → H → (loc, log_var)`` of ``Δs = s' - s``, one ReLU hidden layer.

    The first layer is kept as one ``nn.Linear`` over ``cat(s, a, z)``; :meth:`hidden_sa` and
    :meth:`hidden_z` give its two parts separately so that callers evaluating many ``z`` for
    the same ``(s, a)`` (a belief grid, a batch of tasks) pay for each part once.

    Args:
        state_dim: size of ``s``.
        action_dim: size of ``a``.
        z_dim: size of ``z``.
        hidden: width H (48 pendulum, 64 cartpole).
        min_log_var: floor of the predicted log variance.
        angle_dims: state dims the first layer sees as ``(sin, cos)`` (:class:`AngleFeatures`).

    Example:
        >>> net = GaussianDynamicsNet(2, 1, 1)
        >>> loc, log_var = net(torch.zeros(5, 2), torch.zeros(5, 1), torch.zeros(5, 1))
        >>> loc.shape, bool((log_var >= -8).all())
        (torch.Size([5, 2]), True)
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        z_dim: int,
        hidden: int = 48,
        min_log_var: float = -8.0,
        angle_dims: Sequence[int] = (),
    ) -> None:
        super().__init__()
        self.state_dim, self.action_dim, self.z_dim = state_dim, action_dim, z_dim
        self.min_log_var = min_log_var
        self.input_norm = Affine(state_dim + action_dim)
        self.features = AngleFeatures(state_dim + action_dim, angle_dims)
        self.sa_dim = self.features.out_dim
        self.hidden = nn.Linear(self.sa_dim + z_dim, hidden)
        self.out = nn.Linear(hidden, 2 * state_dim)

    def sa_features(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """What the first layer reads of ``(s, a)``: standardised, angles as ``(sin, cos)``."""
        return self.features(self.input_norm(torch.cat((state, action), -1)), state)

    def hidden_sa(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The ``(s, a)`` part of the first layer's pre-activation, bias included."""
        x = self.sa_features(state, action)
        w = self.hidden.weight[:, : self.sa_dim]
        return torch.nn.functional.linear(x, w, self.hidden.bias)

    def hidden_z(self, z: torch.Tensor) -> torch.Tensor:
        """The ``z`` part of the first layer's pre-activation."""
        return z @ self.hidden.weight[:, self.sa_dim :].T

    def head(self, pre_activation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(loc, log_var)`` from the first layer's pre-activation."""
        loc, log_var = self.out(torch.relu(pre_activation)).chunk(2, -1)
        return loc, log_var.clamp_min(self.min_log_var)

    def forward(
        self, state: torch.Tensor, action: torch.Tensor, z: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        return self.head(self.hidden_sa(state, action) + self.hidden_z(z))

    def log_prob(
        self, state: torch.Tensor, action: torch.Tensor, z: torch.Tensor, delta: torch.Tensor
    ) -> torch.Tensor:
        """``log P̂(Δs | s, a, z)``, summed over state dims (shape ``[*batch]``)."""
        loc, log_var = self(state, action, z)
        return gaussian_log_prob(delta, loc, log_var)


class LatentDynamicsDecoder(TensorDictModule):
    """:class:`GaussianDynamicsNet` as a TensorDictModule.

    Reads ``in_keys = (state, action, z)`` and writes ``out_keys = (Δs loc, Δs log-variance)``.

    Example:
        >>> from tensordict import TensorDict
        >>> dec = LatentDynamicsDecoder(state_dim=2, action_dim=1, z_dim=1)
        >>> td = TensorDict(observation=torch.zeros(4, 2), action=torch.zeros(4, 1),
        ...                 z=torch.zeros(4, 1), batch_size=[4])
        >>> dec(td)["delta_loc"].shape
        torch.Size([4, 2])
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        z_dim: int,
        hidden: int = 48,
        min_log_var: float = -8.0,
        in_keys: Sequence = ("observation", "action", "z"),
        out_keys: Sequence = ("delta_loc", "delta_log_var"),
    ) -> None:
        net = GaussianDynamicsNet(state_dim, action_dim, z_dim, hidden, min_log_var)
        super().__init__(net, in_keys=list(in_keys), out_keys=list(out_keys))

    @property
    def net(self) -> GaussianDynamicsNet:
        return self.module
