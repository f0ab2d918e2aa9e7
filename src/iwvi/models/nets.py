"""Small building blocks shared by the model networks."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import torch
from torch import nn

__all__ = ["Affine", "AngleFeatures", "mlp"]


def mlp(
    in_dim: int,
    hidden: Sequence[int],
    out_dim: int,
    activation: type[nn.Module] = nn.ReLU,
) -> nn.Sequential:
    """``in_dim → hidden[0] → … → out_dim`` with ``activation`` between layers (none at the end).

    Example:
        >>> mlp(3, [32, 32], 2)(torch.zeros(5, 3)).shape
        torch.Size([5, 2])
    """
    layers: list[nn.Module] = []
    sizes = [in_dim, *hidden]
    for a, b in itertools.pairwise(sizes):
        layers += [nn.Linear(a, b), activation()]
    layers.append(nn.Linear(sizes[-1], out_dim))
    return nn.Sequential(*layers)


class Affine(nn.Module):
    """Fixed elementwise ``(x - loc) / scale`` (buffers, saved with the model; identity by default).

    ``fitted`` (a saved boolean buffer) says whether :meth:`fit` has set the statistics.

    Example:
        >>> norm = Affine(2)
        >>> norm.fit(torch.tensor([[0.0, 10.0], [2.0, 30.0]]))
        >>> norm(torch.tensor([[1.0, 20.0]]))
        tensor([[0., 0.]])
        >>> bool(norm.fitted)
        True
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("loc", torch.zeros(dim))
        self.register_buffer("scale", torch.ones(dim))
        self.register_buffer("fitted", torch.tensor(False))

    @torch.no_grad()
    def fit(self, x: torch.Tensor, min_scale: float = 1e-3) -> None:
        """Sets ``loc``/``scale`` to the mean/std of ``x`` over all leading dims.

        A dimension whose std is below ``min_scale`` (a constant input) keeps scale 1, so
        tiny fluctuations around it are not blown up.
        """
        flat = x.reshape(-1, x.shape[-1])
        std = flat.std(0)
        self.loc.copy_(flat.mean(0))
        self.scale.copy_(torch.where(std > min_scale, std, torch.ones_like(std)))
        self.fitted.fill_(True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.loc) / self.scale


class AngleFeatures(nn.Module):
    """Replaces the angle columns of a network input by ``(sin, cos)`` of the raw angles.

    The state stays unwrapped (the reward needs the turn count); only what a network sees is
    periodic, so an angle no training task reached (a random policy spins a pendulum to
    |θ| > 100 rad) is not an extrapolation. With no angle dims it is the identity.

    Args:
        in_dim: size of the input ``x``.
        angle_dims: columns of ``x`` (and of the state) that are angles.

    Example:
        >>> feat = AngleFeatures(3, angle_dims=(0,))
        >>> x = torch.tensor([[0.5, 1.0, 2.0]])  # e.g. a standardised (θ, θ̇, a)
        >>> feat(x, state=torch.tensor([[3.1416, 1.0]])).round(decimals=3)
        tensor([[ 1.,  2., -0., -1.]])
        >>> feat.out_dim
        4
    """

    def __init__(self, in_dim: int, angle_dims: Sequence[int] = ()) -> None:
        super().__init__()
        angles = sorted(set(angle_dims))
        if any(not 0 <= d < in_dim for d in angles):
            raise ValueError(f"angle_dims={tuple(angle_dims)}; expected indices in [0, {in_dim})")
        keep = [d for d in range(in_dim) if d not in angles]
        self.register_buffer("angles", torch.tensor(angles, dtype=torch.long), persistent=False)
        self.register_buffer("keep", torch.tensor(keep, dtype=torch.long), persistent=False)
        self.out_dim = in_dim + len(angles)

    def forward(self, x: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        if not len(self.angles):
            return x
        theta = state.index_select(-1, self.angles)
        return torch.cat((x.index_select(-1, self.keep), theta.sin(), theta.cos()), -1)
