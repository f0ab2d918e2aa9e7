"""The permutation-invariant set encoder q_φ(z | D_m) (eq. 11, eqs. 3 and 11)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn

from iwvi.config.model import AGGREGATIONS
from iwvi.models.nets import Affine, AngleFeatures, mlp

__all__ = ["AGGREGATIONS", "SetEncoder", "SetEncoderNet", "task_batch"]


class SetEncoderNet(nn.Module):
    """``f_φ(s, a, Δs)`` per transition, aggregated over the set, then a head to ``(μ, log σ²)``.

    Args:
        state_dim: size of ``s``.
        action_dim: size of ``a``.
        z_dim: size of ``z``.
        hidden: widths of ``f_φ`` and of the head (``(32, 32, 32)``).
        aggregation: ``"sum"`` (eq. 11), ``"mean"`` or ``"sqrt"`` (sum divided by √n).
        min_log_var: floor of log σ².
        angle_dims: state dims ``f_φ`` sees as ``(sin, cos)`` (:class:`~iwvi.models.nets.AngleFeatures`).

    Inputs are ``[..., N, dim]``; an optional ``mask [..., N]`` marks real transitions of a
    padded set. Outputs are ``[..., z_dim]``.

    Example:
        >>> enc = SetEncoderNet(2, 1, 1)
        >>> s, a, d = torch.randn(3, 50, 2), torch.randn(3, 50, 1), torch.randn(3, 50, 2)
        >>> loc, log_var = enc(s, a, d)
        >>> loc.shape
        torch.Size([3, 1])
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        z_dim: int,
        hidden: Sequence[int] = (32, 32, 32),
        aggregation: str = "sum",
        min_log_var: float = -8.0,
        angle_dims: Sequence[int] = (),
    ) -> None:
        super().__init__()
        if aggregation not in AGGREGATIONS:
            raise ValueError(f"aggregation={aggregation!r}; expected one of {AGGREGATIONS}")
        self.z_dim, self.aggregation, self.min_log_var = z_dim, aggregation, min_log_var
        in_dim = 2 * state_dim + action_dim
        self.input_norm = Affine(in_dim)
        self.features = AngleFeatures(in_dim, angle_dims)
        self.phi = mlp(self.features.out_dim, hidden, 2 * z_dim)
        self.head = mlp(2 * z_dim, hidden, 2 * z_dim)

    def forward(
        self,
        state: torch.Tensor,
        action: torch.Tensor,
        delta: torch.Tensor,
        mask: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.features(self.input_norm(torch.cat((state, action, delta), -1)), state)
        features = self.phi(x)
        if mask is not None:
            mask = mask.to(features.dtype).unsqueeze(-1)
            features = features * mask
            count = mask.sum(-2)
        else:
            count = torch.full_like(features[..., :1, :1].squeeze(-2), features.shape[-2])
        pooled = features.sum(-2)
        if self.aggregation == "mean":
            pooled = pooled / count.clamp_min(1)
        elif self.aggregation == "sqrt":
            pooled = pooled / count.clamp_min(1).sqrt()
        loc, log_var = self.head(pooled).chunk(2, -1)
        return loc, log_var.clamp_min(self.min_log_var)


class SetEncoder(TensorDictModule):
    """:class:`SetEncoderNet` as a TensorDictModule over a batch of tasks.

    It reads a tensordict of batch ``[M]`` whose entries are the tasks' transitions
    ``[M, N, ...]`` (see :func:`task_batch`) and writes ``z_loc``/``z_log_var`` ``[M, z_dim]``.
    With ``mask_key`` set, a bool ``[M, N]`` entry marks the real transitions of padded sets.
    The Δs input is computed from ``next_state_key`` and ``state_key``.

    Example:
        >>> from tensordict import TensorDict
        >>> enc = SetEncoder(state_dim=2, action_dim=1, z_dim=1)
        >>> tasks = TensorDict({"observation": torch.randn(3, 10, 2), "action": torch.randn(3, 10, 1),
        ...                     ("next", "observation"): torch.randn(3, 10, 2)}, batch_size=[3])
        >>> enc(tasks)["z_loc"].shape
        torch.Size([3, 1])
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        z_dim: int,
        hidden: Sequence[int] = (32, 32, 32),
        aggregation: str = "sum",
        min_log_var: float = -8.0,
        state_key="observation",
        action_key="action",
        next_state_key=("next", "observation"),
        mask_key=None,
        out_keys: Sequence = ("z_loc", "z_log_var"),
    ) -> None:
        net = _DeltaInput(
            SetEncoderNet(state_dim, action_dim, z_dim, hidden, aggregation, min_log_var)
        )
        in_keys = [state_key, action_key, next_state_key] + ([mask_key] if mask_key else [])
        super().__init__(net, in_keys=in_keys, out_keys=list(out_keys))

    @property
    def net(self) -> SetEncoderNet:
        return self.module.encoder


class _DeltaInput(nn.Module):
    """Feeds ``Δs = s' - s`` to the encoder instead of ``s'``."""

    def __init__(self, encoder: SetEncoderNet) -> None:
        super().__init__()
        self.encoder = encoder

    def forward(self, state, action, next_state, mask=None):
        return self.encoder(state, action, next_state - state, mask)


def task_batch(data: TensorDictBase) -> TensorDictBase:
    """A view of an ``[M, N]`` dataset with batch size ``[M]``, the layout :class:`SetEncoder` reads.

    Example:
        >>> from tensordict import TensorDict
        >>> task_batch(TensorDict(x=torch.zeros(3, 4), batch_size=[3, 4])).batch_size
        torch.Size([3])
    """
    tasks = data.copy()
    tasks.batch_size = data.batch_size[:1]
    return tasks
