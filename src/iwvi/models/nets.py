"""Small building blocks shared by the model networks."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import torch
from torch import nn

__all__ = ["Affine", "mlp"]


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

    Example:
        >>> norm = Affine(2)
        >>> norm.fit(torch.tensor([[0.0, 10.0], [2.0, 30.0]]))
        >>> norm(torch.tensor([[1.0, 20.0]]))
        tensor([[0., 0.]])
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.register_buffer("loc", torch.zeros(dim))
        self.register_buffer("scale", torch.ones(dim))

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

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.loc) / self.scale
