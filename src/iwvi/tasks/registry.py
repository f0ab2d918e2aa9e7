"""Name → task-family registry, so configs and recipes can say ``task=pendulum``."""

from __future__ import annotations

from typing import Any

from iwvi.tasks.base import TaskFamily
from iwvi.tasks.cartpole import CartpoleSwingUp
from iwvi.tasks.pendulum import ViscousPendulum

__all__ = ["available_families", "make_family", "register_family"]

_FAMILIES: dict[str, type[TaskFamily]] = {
    "pendulum": ViscousPendulum,
    "cartpole": CartpoleSwingUp,
}

# Settings of the authors' code where it departs from the paper's appendix (SPEC §1).
_VARIANTS: dict[str, dict[str, dict[str, Any]]] = {
    "pendulum": {"paper": {}, "ref": {}},
    "cartpole": {
        "paper": {},
        "ref": {"pole_length_range": (0.3, 0.4), "initial_law": "ref"},
    },
}


def register_family(name: str, family_cls: type[TaskFamily]) -> None:
    """Makes a user-defined family available to :func:`make_family` and the recipes.

    Example:
        >>> class MyPendulum(ViscousPendulum):
        ...     name = "my_pendulum"
        >>> register_family("my_pendulum", MyPendulum)
        >>> make_family("my_pendulum").name
        'my_pendulum'
    """
    if not (isinstance(family_cls, type) and issubclass(family_cls, TaskFamily)):
        raise TypeError(f"family_cls must be a TaskFamily subclass, got {family_cls!r}")
    _FAMILIES[name] = family_cls
    _VARIANTS.setdefault(name, {"paper": {}})


def available_families() -> list[str]:
    return sorted(_FAMILIES)


def make_family(name: str, variant: str = "paper", **overrides: Any) -> TaskFamily:
    """Builds a task family by name.

    Args:
        name: a registered family (``"pendulum"``, ``"cartpole"`` or one of yours).
        variant: ``"paper"`` (the paper's appendix) or ``"ref"`` (the authors' code).
        **overrides: constructor arguments that replace the variant's values.

    Example:
        >>> make_family("cartpole", variant="ref").params
        UniformBox(pole_mass=[0.05, 0.3], pole_length=[0.3, 0.4])
    """
    if name not in _FAMILIES:
        raise ValueError(f"task={name!r} is unknown; expected one of {available_families()}")
    variants = _VARIANTS[name]
    if variant not in variants:
        raise ValueError(
            f"variant={variant!r} for task {name!r}; expected one of {sorted(variants)}"
        )
    kwargs = {**variants[variant], **overrides}
    return _FAMILIES[name](**kwargs)
