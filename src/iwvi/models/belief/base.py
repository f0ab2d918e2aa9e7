"""The base of every belief updater: the decoder, the Gaussian prior and the belief-state protocol."""

from __future__ import annotations

import abc
from collections.abc import Callable, Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase, is_tensor_collection
from torch import nn
from torchrl.data import Composite, Unbounded

from iwvi.models.belief.numerics import ZFunction, gauss_hermite
from iwvi.models.decoder import GaussianDynamicsNet, LatentDynamicsDecoder

__all__ = ["Batch", "BeliefUpdater"]

Batch = int | Sequence[int] | torch.Size
"""A batch shape: an int or a sequence of ints."""


def _as_net(decoder: GaussianDynamicsNet | LatentDynamicsDecoder) -> GaussianDynamicsNet:
    if isinstance(decoder, LatentDynamicsDecoder):
        decoder = decoder.net
    if not isinstance(decoder, GaussianDynamicsNet):
        raise TypeError(f"decoder must be a GaussianDynamicsNet; got {type(decoder).__name__}")
    return decoder


def _as_size(batch_size: Batch) -> torch.Size:
    return torch.Size([batch_size]) if isinstance(batch_size, int) else torch.Size(batch_size)


def _spec_like(td: TensorDictBase) -> Composite:
    specs = {
        key: _spec_like(value)
        if is_tensor_collection(value)
        else Unbounded(shape=value.shape, dtype=value.dtype, device=value.device)
        for key, value in td.items()
    }
    return Composite(specs, shape=td.batch_size, device=td.device)


class BeliefUpdater(nn.Module, abc.ABC):
    """Base class: the decoder, the Gaussian prior (buffers) and the belief-state protocol.

    Subclasses implement :meth:`_update` on a flat batch and may add per-env state through
    :meth:`_extra_state` (the two hooks, as ``_step``/``_reset`` are TorchRL's transform hooks);
    :meth:`from_config` builds one from a run's belief config, for
    :func:`~iwvi.models.belief.registry.register_belief`. :meth:`update` flattens any batch
    shape and runs without autograd; the large ``[envs, points, ..., hidden]`` intermediates
    can be computed with :meth:`_in_blocks` in blocks of envs of at most ``block_elements``
    elements, so that they stay in cache.

    Args:
        decoder: the frozen decoder (a :class:`GaussianDynamicsNet` or the
            :class:`LatentDynamicsDecoder` wrapping one).
        prior_loc: mean of the prior ``N(loc, diag e^log_var)``, shape ``[z_dim]``; 0 by
            default.
        prior_log_var: its log variance, shape ``[z_dim]``; 0 (unit variance) by default.
        block_elements: size of a block of envs, in elements of its largest intermediate.
    """

    def __init__(
        self,
        decoder: GaussianDynamicsNet | LatentDynamicsDecoder,
        prior_loc: torch.Tensor | Sequence[float] | None = None,
        prior_log_var: torch.Tensor | Sequence[float] | None = None,
        block_elements: int = 2**19,
    ) -> None:
        super().__init__()
        decoder = _as_net(decoder)
        if block_elements < 1:
            raise ValueError(f"block_elements={block_elements}; expected an integer >= 1")
        self.decoder = decoder
        self.block_elements = block_elements
        zeros = torch.zeros(decoder.z_dim)
        self.register_buffer("prior_loc", self._check_prior("loc", prior_loc, zeros))
        self.register_buffer("prior_log_var", self._check_prior("log_var", prior_log_var, zeros))

    @classmethod
    def from_config(
        cls,
        config: Any,
        decoder: GaussianDynamicsNet | LatentDynamicsDecoder,
        prior_loc: torch.Tensor,
        prior_log_var: torch.Tensor,
        horizon: int,
        prior_density: ZFunction | None = None,
    ) -> BeliefUpdater:
        """The updater for ``config`` (a :class:`~iwvi.config.BeliefConfig`) and the prior.

        ``horizon`` is the episode length; ``prior_density`` the exact prior log-density when
        β⁰ is not Gaussian (a VampPrior mixture), with ``(prior_loc, prior_log_var)`` its
        moment-matched Gaussian. This default reads nothing from ``config`` and uses the
        Gaussian alone: ``cls(decoder, prior_loc, prior_log_var)``; an updater with options
        overrides it.

        Example:
            >>> from iwvi.config import BeliefConfig
            >>> from iwvi.models.belief import GaussianFilterBelief
            >>> net = GaussianDynamicsNet(2, 1, 1)
            >>> GaussianFilterBelief.from_config(
            ...     BeliefConfig(iterations=3), net, torch.zeros(1), torch.zeros(1), 200
            ... ).num_iters
            3
        """
        return cls(decoder, prior_loc, prior_log_var)

    @property
    def z_dim(self) -> int:
        return self.decoder.z_dim

    @torch.no_grad()
    def set_prior(
        self, loc: torch.Tensor | Sequence[float], log_var: torch.Tensor | Sequence[float]
    ) -> None:
        """Replaces the prior (e.g. a refitted β⁰ Gaussian); beliefs must be re-initialised."""
        self.prior_loc.copy_(self._check_prior("loc", loc))
        self.prior_log_var.copy_(self._check_prior("log_var", log_var))

    def _check_prior(self, name: str, value, default: torch.Tensor | None = None) -> torch.Tensor:
        value = default if value is None else torch.as_tensor(value, dtype=torch.float32)
        if value.shape != (self.decoder.z_dim,):
            raise ValueError(
                f"prior_{name} has shape {tuple(value.shape)}; expected ({self.decoder.z_dim},)"
            )
        return value.clone()

    def init_state(self, batch_size: Batch) -> TensorDict:
        """The belief at ``t = 0`` (the prior) for ``batch_size`` envs."""
        batch_size = _as_size(batch_size)
        shape = (*batch_size, self.z_dim)
        return TensorDict(
            loc=self.prior_loc.expand(shape).clone(),
            log_var=self.prior_log_var.expand(shape).clone(),
            **self._extra_state(batch_size),
            batch_size=batch_size,
            device=self.prior_loc.device,
        )

    def state_spec(self, batch_size: Batch) -> Composite:
        """A :class:`~torchrl.data.Composite` of ``Unbounded`` leaves like :meth:`init_state`."""
        return _spec_like(self.init_state(batch_size))

    @torch.no_grad()
    def update(
        self,
        belief: TensorDictBase,
        state: torch.Tensor,
        action: torch.Tensor,
        next_state: torch.Tensor,
    ) -> TensorDict:
        """The belief after one transition per env (a new TensorDict; ``belief`` is untouched).

        ``state``, ``action``, ``next_state`` have shape ``[*belief.batch_size, dim]``.
        """
        batch_size = belief.batch_size
        flat = belief.reshape(-1)
        delta = (next_state - state).reshape(-1, state.shape[-1])
        state, action = state.reshape(-1, state.shape[-1]), action.reshape(-1, action.shape[-1])
        return self._update(flat, state, action, delta).reshape(batch_size)

    def _extra_state(self, batch_size: torch.Size) -> dict[str, torch.Tensor | TensorDict]:
        """Per-env state beyond ``loc``/``log_var`` at ``t = 0``."""
        return {}

    def _set_quadrature(self, num_nodes: int, min_nodes: int = 2) -> None:
        """Registers the Gauss–Hermite ``nodes``/``weights`` buffers (``num_nodes`` per dim)."""
        if num_nodes < min_nodes:
            raise ValueError(f"num_nodes={num_nodes}; expected an integer >= {min_nodes}")
        nodes, weights = gauss_hermite(num_nodes, self.z_dim)
        self.register_buffer("nodes", nodes, persistent=False)
        self.register_buffer("weights", weights, persistent=False)

    def _in_blocks(self, fn: Callable, elements_per_env: int, *args):
        """``fn(*args)`` over blocks of envs of at most ``block_elements`` intermediate elements.

        ``args`` are tensors or tensordicts with the envs along dim 0; results are concatenated.
        """
        block = max(1, self.block_elements // elements_per_env)
        if block >= len(args[0]):
            return fn(*args)
        return torch.cat(
            [fn(*chunk) for chunk in zip(*(a.split(block) for a in args), strict=True)]
        )

    @abc.abstractmethod
    def _update(
        self, belief: TensorDictBase, state: torch.Tensor, action: torch.Tensor, delta: torch.Tensor
    ) -> TensorDict:
        """:meth:`update` on a flat batch ``[b]`` with ``delta = next_state - state``."""
