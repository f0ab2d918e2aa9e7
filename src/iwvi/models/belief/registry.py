"""The belief registry: the updaters by the kind that names them in a run's config.

A kind maps to a factory ``(config, decoder, prior_loc, prior_log_var, horizon,
prior_density) -> BeliefUpdater``; registering a :class:`BeliefUpdater` subclass registers
its :meth:`~iwvi.models.belief.base.BeliefUpdater.from_config`. ``belief.kind`` of
:class:`~iwvi.config.BeliefConfig` must be one of :func:`available_beliefs`, and
:func:`~iwvi.trainers.builders.make_belief` builds through :func:`belief_factory`.
"""

from __future__ import annotations

from collections.abc import Callable

from iwvi.models.belief.base import BeliefUpdater

__all__ = ["BeliefFactory", "available_beliefs", "belief_factory", "register_belief"]

BeliefFactory = Callable[..., BeliefUpdater]
"""``(config, decoder, prior_loc, prior_log_var, horizon, prior_density) -> BeliefUpdater``."""

_FACTORIES: dict[str, BeliefFactory] = {}


def register_belief(
    kind: str, updater: type[BeliefUpdater] | BeliefFactory, *, replace: bool = False
) -> None:
    """Makes ``kind`` name ``updater`` (a :class:`BeliefUpdater` subclass or a factory).

    A kind already registered raises unless ``replace``.

    Example:
        >>> from iwvi.models.belief import GaussianFilterBelief
        >>> def one_step_filter(config, decoder, prior_loc, prior_log_var, horizon, density):
        ...     return GaussianFilterBelief(decoder, prior_loc, prior_log_var, num_iters=1)
        >>> register_belief("one_step_filter", one_step_filter)
        >>> "one_step_filter" in available_beliefs()
        True
    """
    if not (isinstance(kind, str) and kind):
        raise ValueError(f"belief kind={kind!r}; expected a non-empty string")
    if isinstance(updater, type) and issubclass(updater, BeliefUpdater):
        factory = updater.from_config
    elif callable(updater) and not isinstance(updater, type):
        factory = updater
    else:
        raise TypeError(
            f"belief {kind!r}: got {updater!r}; expected a BeliefUpdater subclass or a factory"
        )
    if kind in _FACTORIES and not replace:
        raise ValueError(
            f"belief kind {kind!r} is already registered; pass replace=True to replace it"
        )
    _FACTORIES[kind] = factory


def available_beliefs() -> tuple[str, ...]:
    """The registered kinds, in registration order.

    Example:
        >>> available_beliefs()[:3]
        ('grid', 'filter', 'variational')
    """
    return tuple(_FACTORIES)


def belief_factory(kind: str) -> BeliefFactory:
    """The factory registered as ``kind``; a ``ValueError`` naming the kinds otherwise.

    Example:
        >>> belief_factory("grid").__name__
        'from_config'
    """
    if kind not in _FACTORIES:
        raise ValueError(f"belief.kind={kind!r}; expected one of {available_beliefs()}")
    return _FACTORIES[kind]
