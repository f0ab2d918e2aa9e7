"""The online belief over the task latent ``z`` (the augmented state of the BAMDP;
docs/concepts.md, "Belief updates").

After ``t`` steps of an episode the belief is the diagonal Gaussian ``q_b`` minimising

    F(q) = -E_{z~q} Σ_{k<t} log P̂(Δs_k | s_k, a_k, z) + KL(q ‖ prior),

with ``P̂`` the frozen decoder (:class:`~iwvi.models.GaussianDynamicsNet`). At ``t = 0`` it
is the prior. Every updater keeps all per-environment state in a TensorDict (``"loc"``,
``"log_var"`` and whatever the method needs), so partial resets, replay and checkpoints need
no special case. One module per updater, each registered under the kind that
``belief.kind`` names:

- ``"grid"``, :class:`GridBelief` (default): exact log-posterior on a fixed grid over ``z``,
  one decoder evaluation per grid point per step, fitted by the reverse-KL Gaussian (F's
  minimiser); ``z_dim <= 3``.
- ``"variational"``, :class:`VariationalBelief`: F itself over a history buffer, a few
  natural-gradient steps per transition, warm-started; any ``z_dim``.
- ``"filter"``, :class:`GaussianFilterBelief`: one variational step per transition on the
  last transition only, with the previous belief as prior (streaming VI, O(B) decoder
  calls); any ``z_dim``.

:class:`BeliefUpdater` is their base (:class:`HistoryBelief` for updaters that keep the
episode), :mod:`~iwvi.models.belief.numerics` their shared quadrature and Newton steps,
:func:`register_belief` adds a kind, and :class:`BeliefUpdate` wraps any updater as a
TensorDictModule. The authors' brute-force update, a reference for accuracy checks, lives in
``benchmarks/belief_reference.py``.

Example:
    >>> available_beliefs()[:3]
    ('grid', 'filter', 'variational')
"""

from iwvi.models.belief.base import Batch, BeliefUpdater
from iwvi.models.belief.gaussian_filter import GaussianFilterBelief
from iwvi.models.belief.grid import MAX_GRID_Z_DIM, GridBelief
from iwvi.models.belief.history import HistoryBelief
from iwvi.models.belief.module import BeliefUpdate
from iwvi.models.belief.numerics import ZFunction, gauss_hermite, gaussian_kl, minimise_free_energy
from iwvi.models.belief.registry import (
    BeliefFactory,
    available_beliefs,
    belief_factory,
    register_belief,
)
from iwvi.models.belief.variational import VariationalBelief

register_belief("grid", GridBelief)
register_belief("filter", GaussianFilterBelief)
register_belief("variational", VariationalBelief)

__all__ = [
    "MAX_GRID_Z_DIM",
    "Batch",
    "BeliefFactory",
    "BeliefUpdate",
    "BeliefUpdater",
    "GaussianFilterBelief",
    "GridBelief",
    "HistoryBelief",
    "VariationalBelief",
    "ZFunction",
    "available_beliefs",
    "belief_factory",
    "gauss_hermite",
    "gaussian_kl",
    "minimise_free_energy",
    "register_belief",
]
