"""``make_*`` builders that turn the typed config into components (TorchRL recipe style)."""

from __future__ import annotations

import torch

from iwvi.config import BeliefConfig
from iwvi.models.belief import BeliefUpdater, GaussianFilterBelief, GridBelief, VariationalBelief
from iwvi.models.decoder import GaussianDynamicsNet

__all__ = ["make_belief"]


def make_belief(
    config: BeliefConfig,
    decoder: GaussianDynamicsNet,
    prior_loc: torch.Tensor,
    prior_log_var: torch.Tensor,
    horizon: int,
) -> BeliefUpdater:
    """The belief updater named by ``config.kind`` over ``decoder`` with the given prior.

    Example:
        >>> from iwvi.models import GaussianDynamicsNet
        >>> net = GaussianDynamicsNet(2, 1, 1)
        >>> type(make_belief(BeliefConfig(), net, torch.zeros(1), torch.zeros(1), 200)).__name__
        'GridBelief'
    """
    if config.kind == "grid":
        return GridBelief(
            decoder, prior_loc, prior_log_var, grid_size=config.grid_size, span=config.grid_span
        )
    if config.kind == "filter":
        return GaussianFilterBelief(decoder, prior_loc, prior_log_var, num_iters=config.iterations)
    return VariationalBelief(
        decoder, prior_loc, prior_log_var, horizon=horizon, num_iters=config.iterations
    )
