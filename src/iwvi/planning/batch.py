"""What a SAC gradient step reads: a batch of transitions as plain tensors (:class:`SACBatch`),
and whether the device multiplies bfloat16 natively (:func:`native_bf16`)."""

from __future__ import annotations

from typing import NamedTuple

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

__all__ = ["SACBatch", "native_bf16"]


def native_bf16(device: str | torch.device = "cpu") -> bool:
    """Whether ``device`` multiplies bfloat16 matrices in hardware: a CUDA GPU that supports
    bf16, or a CPU with AMX tiles or AVX512-BF16. Elsewhere bf16 matmuls are emulated and
    slower than float32 (256×256 on an AVX512 CPU without them: 5× slower).

    Example:
        >>> isinstance(native_bf16("cpu"), bool)
        True
    """
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type != "cpu":
        return False
    probes = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    return any(getattr(torch.cpu, name, lambda: False)() for name in probes)


class SACBatch(NamedTuple):
    """A batch of transitions as plain tensors (``n`` rows)."""

    obs: torch.Tensor
    """Concatenated observation keys, ``[n, obs_dim]``."""
    action: torch.Tensor
    """Action taken, ``[n, action_dim]``."""
    reward: torch.Tensor
    """Reward, ``[n]``."""
    terminated: torch.Tensor
    """True where the episode terminated (no bootstrap), ``[n]`` bool."""
    next_obs: torch.Tensor
    """Concatenated next observation keys, ``[n, obs_dim]``."""

    @classmethod
    def from_tensordict(
        cls,
        td: TensorDictBase,
        obs_keys: list[NestedKey],
        action_key: NestedKey = "action",
    ) -> SACBatch:
        """Reads a TorchRL transition batch (``[..., n]``; leading dims are kept).

        Example:
            >>> from tensordict import TensorDict
            >>> td = TensorDict(observation=torch.zeros(4, 2), action=torch.zeros(4, 1),
            ...     next=TensorDict(observation=torch.ones(4, 2), reward=torch.ones(4, 1),
            ...     terminated=torch.zeros(4, 1, dtype=torch.bool), batch_size=[4]),
            ...     batch_size=[4])
            >>> SACBatch.from_tensordict(td, ["observation"]).next_obs.shape
            torch.Size([4, 2])
        """
        nxt = td.get("next")
        return cls(
            obs=torch.cat([td.get(key) for key in obs_keys], -1),
            action=td.get(action_key),
            reward=nxt.get("reward").squeeze(-1),
            terminated=nxt.get("terminated").squeeze(-1),
            next_obs=torch.cat([nxt.get(key) for key in obs_keys], -1),
        )
