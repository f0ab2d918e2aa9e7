"""``make_*`` builders that turn the typed config into components (TorchRL recipe style)."""

from __future__ import annotations

from collections.abc import Callable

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
    prior_density: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> BeliefUpdater:
    """The belief updater named by ``config.kind`` over ``decoder`` with the given prior.

    ``prior_density`` (e.g. the VampPrior's :class:`~iwvi.models.GaussianMixture`) is the
    exact prior of the grid belief; the filter and variational beliefs need a Gaussian prior
    and use ``(prior_loc, prior_log_var)`` alone (pass the mixture's moment-matched Gaussian).

    Example:
        >>> from iwvi.models import GaussianDynamicsNet
        >>> net = GaussianDynamicsNet(2, 1, 1)
        >>> type(make_belief(BeliefConfig(), net, torch.zeros(1), torch.zeros(1), 200)).__name__
        'GridBelief'
    """
    if config.kind == "grid":
        return GridBelief(
            decoder,
            prior_loc,
            prior_log_var,
            grid_size=config.grid_size,
            span=config.grid_span,
            prior_density=prior_density,
        )
    if config.kind == "filter":
        return GaussianFilterBelief(decoder, prior_loc, prior_log_var, num_iters=config.iterations)
    return VariationalBelief(
        decoder, prior_loc, prior_log_var, horizon=horizon, num_iters=config.iterations
    )
