"""Name → task-family registry, so configs and recipes can say ``task=pendulum``.

A family is found, in this order, as a name registered with :func:`register_family`, an
import path ``"module:Class"`` (see :mod:`iwvi.tasks.resolve`), or the name of an entry
point of the group ``iwvi.task_families`` of an installed package.
"""

from __future__ import annotations

from typing import Any

from iwvi.tasks.base import TaskFamily
from iwvi.tasks.cartpole import CartpoleSwingUp
from iwvi.tasks.pendulum import ViscousPendulum
from iwvi.tasks.resolve import UnknownFamilyError, entry_point_families, load_family_class

__all__ = [
    "UnknownFamilyError",
    "available_families",
    "family_class",
    "make_family",
    "register_family",
    "variant_settings",
]

_FAMILIES: dict[str, type[TaskFamily]] = {
    "pendulum": ViscousPendulum,
    "cartpole": CartpoleSwingUp,
}

_OPTIONAL: dict[str, tuple[str, str]] = {
    "halfcheetah": ("iwvi.tasks.mujoco:HalfCheetahMassDamping", "mujoco"),
}
"""Families that need an optional dependency: name → (import path, extra); imported on use."""

# Settings of the authors' code where it departs from the paper's appendix.
_VARIANTS: dict[str, dict[str, dict[str, Any]]] = {
    "pendulum": {"paper": {}, "ref": {}, "authors": {}},
    "cartpole": {
        "paper": {},
        "ref": {"pole_length_range": (0.3, 0.4), "initial_law": "ref"},
        # the authors' environment as a whole: their pole lengths, initial law and reward
        "authors": {
            "pole_length_range": (0.3, 0.4),
            "initial_law": "authors",
            "reward_state": "post",
        },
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
    _VARIANTS.setdefault(name, {"paper": {}, "authors": {}})


def available_families() -> list[str]:
    """Registered names and installed entry points (``iwvi.task_families``), sorted.

    Example:
        >>> {"cartpole", "pendulum"} <= set(available_families())
        True
    """
    return sorted(set(_FAMILIES) | set(_OPTIONAL) | set(entry_point_families()))


def family_class(name: str) -> type[TaskFamily]:
    """The class a family name or an import path ``"module:Class"`` stands for.

    Raises:
        UnknownFamilyError: (a ``ValueError``) naming what was given and what is available.

    Example:
        >>> family_class("iwvi.tasks.pendulum:ViscousPendulum").__name__
        'ViscousPendulum'
    """
    if name in _FAMILIES:
        return _FAMILIES[name]
    if name in _OPTIONAL:
        path, extra = _OPTIONAL[name]
        try:
            return load_family_class(path, available_families())
        except ModuleNotFoundError as err:
            raise UnknownFamilyError(
                f"task={name!r} needs the {extra!r} package ({err}); install it with "
                f"pip install 'iwvi[{extra}]'"
            ) from None
    if ":" in name:
        return load_family_class(name, available_families())
    entry_points = entry_point_families()
    if name in entry_points:
        return load_family_class(entry_points[name], available_families())
    raise UnknownFamilyError(
        f"task={name!r} is unknown; expected one of {available_families()} (registered with "
        "iwvi.tasks.register_family or installed under the entry-point group "
        "'iwvi.task_families') or an import path 'module:Class'"
    )


def variant_settings(name: str, variant: str = "paper") -> dict[str, Any]:
    """The constructor arguments ``variant`` sets for family ``name`` (a copy; ``{}`` where
    it is the paper's family), so two variants can be told apart without building them.

    Raises:
        ValueError: naming the variant and the variants ``name`` has.

    Example:
        >>> variant_settings("pendulum", "authors") == variant_settings("pendulum")
        True
        >>> variant_settings("cartpole", "ref")
        {'pole_length_range': (0.3, 0.4), 'initial_law': 'ref'}
    """
    variants = _VARIANTS.get(name, {"paper": {}, "authors": {}})
    if variant not in variants:
        raise ValueError(
            f"variant={variant!r} for task {name!r}; expected one of {sorted(variants)}"
        )
    return dict(variants[variant])


def make_family(name: str, variant: str = "paper", **overrides: Any) -> TaskFamily:
    """Builds a task family by name.

    Args:
        name: a registered family (``"pendulum"``, ``"cartpole"`` or one of yours), an
            import path ``"my_module:MyFamily"`` (a module of the working directory or of
            ``PYTHONPATH``), or an installed entry point of ``iwvi.task_families``.
        variant: ``"paper"`` (the paper's appendix), ``"ref"`` (the authors' parameter and
            initial laws) or ``"authors"`` (the authors' environment as a whole, the one
            ``preset=paper`` runs; a family without one of its own is its paper variant).
        **overrides: constructor arguments that replace the variant's values.

    Example:
        >>> make_family("cartpole", variant="ref").params
        UniformBox(pole_mass=[0.05, 0.3], pole_length=[0.3, 0.4])
        >>> make_family("iwvi.tasks.pendulum:ViscousPendulum", viscosity_range=(0, 1)).params
        UniformBox(viscosity=[0, 1])
    """
    family_cls = family_class(name)
    return family_cls(**{**variant_settings(name, variant), **overrides})
