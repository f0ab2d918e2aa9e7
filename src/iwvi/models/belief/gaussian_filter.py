"""The Gaussian filter belief: one streaming variational step per transition, no history."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDict

from iwvi.models.belief.base import BeliefUpdater
from iwvi.models.belief.numerics import ZFunction, minimise_free_energy
from iwvi.models.decoder import GaussianDynamicsNet, LatentDynamicsDecoder, gaussian_log_prob

__all__ = ["GaussianFilterBelief"]


class GaussianFilterBelief(BeliefUpdater):
    """Streaming variational filter: the previous belief is the prior of the next transition.

    Each step minimises ``-E_q log P̂(Δs_t | s_t, a_t, z) + KL(q ‖ q_{t-1})`` by ``num_iters``
    natural-gradient steps from ``q_{t-1}`` with a Gauss–Hermite rule of ``num_nodes`` per
    dimension: ``num_nodes**z_dim`` decoder evaluations per env per iteration and no history.
    For ``z_dim = 1`` it equals F's minimiser when the likelihood is Gaussian in ``z``;
    otherwise each projection to a diagonal Gaussian adds an error (posterior correlations
    between latent dims are dropped at every step; see ``studies/belief_accuracy.py``).

    Example:
        >>> updater = GaussianFilterBelief(GaussianDynamicsNet(2, 1, 2))
        >>> belief = updater.init_state(3)
        >>> s = torch.zeros(3, 2)
        >>> updater.update(belief, s, torch.zeros(3, 1), s + 0.1)["log_var"].shape
        torch.Size([3, 2])
    """

    def __init__(
        self,
        decoder: GaussianDynamicsNet | LatentDynamicsDecoder,
        prior_loc: torch.Tensor | Sequence[float] | None = None,
        prior_log_var: torch.Tensor | Sequence[float] | None = None,
        num_iters: int = 1,
        num_nodes: int = 3,
        block_elements: int = 2**19,
    ) -> None:
        if num_iters < 1:
            raise ValueError(f"num_iters={num_iters}; expected an integer >= 1")
        super().__init__(decoder, prior_loc, prior_log_var, block_elements)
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
    ) -> GaussianFilterBelief:
        """``config.iterations`` steps per transition; the Gaussian prior only."""
        return cls(decoder, prior_loc, prior_log_var, num_iters=config.iterations)

    def _update(self, belief, state, action, delta) -> TensorDict:
        h_sa = self.decoder.hidden_sa(state, action).unsqueeze(-2)  # [b, 1, H]
        delta = delta.unsqueeze(-2)

        def neg_log_lik(z: torch.Tensor) -> torch.Tensor:  # [b, N, d] -> [b, N]
            loc, log_var = self.decoder.head(h_sa + self.decoder.hidden_z(z))
            return -gaussian_log_prob(delta, loc, log_var)

        prev_loc, prev_log_var = belief["loc"], belief["log_var"]
        loc, log_var, _ = minimise_free_energy(
            prev_loc,
            prev_log_var,
            neg_log_lik,
            prev_loc,
            prev_log_var,
            self.nodes,
            self.weights,
            self.num_iters,
        )
        return TensorDict(loc=loc, log_var=log_var, batch_size=belief.batch_size)
