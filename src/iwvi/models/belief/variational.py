"""The variational belief: F over the whole episode, a few warm-started natural-gradient steps."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDict

from iwvi.models.belief.history import HistoryBelief
from iwvi.models.belief.numerics import ZFunction, minimise_free_energy
from iwvi.models.decoder import GaussianDynamicsNet, LatentDynamicsDecoder

__all__ = ["VariationalBelief"]


class VariationalBelief(HistoryBelief):
    """F over the whole episode, minimised by a few warm-started natural-gradient steps.

    Each transition appends to a history buffer of ``horizon`` steps kept in the state (no
    finite exact sufficient statistic exists for a ReLU decoder's likelihood in ``z``), then
    runs ``num_iters`` variational-online-Newton steps from the previous belief, with
    Gauss–Hermite expectations (``num_nodes`` per dimension). A step costs
    ``num_iters · num_nodes**z_dim · horizon`` decoder evaluations per env: the full buffer is
    evaluated (masked) whatever the step count, to avoid host syncs.

    Example:
        >>> updater = VariationalBelief(GaussianDynamicsNet(2, 1, 1), horizon=10)
        >>> belief = updater.init_state(2)
        >>> s = torch.zeros(2, 2)
        >>> belief = updater.update(belief, s, torch.zeros(2, 1), s + 0.1)
        >>> belief["count"], belief["history", "delta"].shape
        (tensor([1, 1]), torch.Size([2, 10, 2]))
    """

    def __init__(
        self,
        decoder: GaussianDynamicsNet | LatentDynamicsDecoder,
        prior_loc: torch.Tensor | Sequence[float] | None = None,
        prior_log_var: torch.Tensor | Sequence[float] | None = None,
        horizon: int = 200,
        num_iters: int = 2,
        num_nodes: int = 5,
        block_elements: int = 2**19,
    ) -> None:
        if num_iters < 1:
            raise ValueError(f"num_iters={num_iters}; expected an integer >= 1")
        super().__init__(decoder, prior_loc, prior_log_var, horizon, block_elements)
        self.num_iters = num_iters
        self._set_quadrature(num_nodes)

    @classmethod
    def from_config(
        cls,
        config: Any,
        decoder: GaussianDynamicsNet | LatentDynamicsDecoder,
        prior_loc: torch.Tensor,
        prior_log_var: torch.Tensor,
        horizon: int,
        prior_density: ZFunction | None = None,
    ) -> VariationalBelief:
        """A history of ``horizon`` steps, ``config.iterations`` steps per transition; the
        Gaussian prior only."""
        return cls(decoder, prior_loc, prior_log_var, horizon=horizon, num_iters=config.iterations)

    def _update(self, belief, state, action, delta) -> TensorDict:
        per_env = self.nodes.shape[0] * self.horizon * self.decoder.hidden.out_features
        return self._in_blocks(self._update_block, per_env, belief, state, action, delta)

    def _update_block(self, belief, state, action, delta) -> TensorDict:
        history, count = self._append(belief, state, action, delta)
        neg_log_lik = self._history_nll(history, count)
        loc, log_var, _ = minimise_free_energy(
            belief["loc"],
            belief["log_var"],
            neg_log_lik,
            self.prior_loc,
            self.prior_log_var,
            self.nodes,
            self.weights,
            self.num_iters,
        )
        return self._new_state(loc, log_var, history, count)
