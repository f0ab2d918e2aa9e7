"""``make_*`` builders that turn the typed config into components (TorchRL recipe style)."""

from __future__ import annotations

from collections.abc import Callable

import torch

from iwvi.config import BeliefConfig
from iwvi.models.belief import BeliefUpdater, belief_factory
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
    """The belief updater registered as ``config.kind`` over ``decoder`` with the given prior.

    Built by the kind's factory in :mod:`iwvi.models.belief.registry` (for a class, its
    ``from_config``). ``prior_density`` (e.g. the VampPrior's
    :class:`~iwvi.models.GaussianMixture`) is the exact prior of the grid belief; the filter
    and variational beliefs need a Gaussian prior and use ``(prior_loc, prior_log_var)`` alone
    (pass the mixture's moment-matched Gaussian).

    Example:
        >>> from iwvi.models import GaussianDynamicsNet
        >>> net = GaussianDynamicsNet(2, 1, 1)
        >>> type(make_belief(BeliefConfig(), net, torch.zeros(1), torch.zeros(1), 200)).__name__
        'GridBelief'
    """
    return belief_factory(config.kind)(
        config, decoder, prior_loc, prior_log_var, horizon, prior_density
    )
