"""The one field checker of the config dataclasses: errors name the class, field, value and
what was expected, so a bad setting fails at construction, before any work starts."""

from __future__ import annotations

from typing import Any

__all__ = ["check_field", "require"]


def require(ok: bool, field_name: str, value: Any, expected: str) -> None:
    """Raises ``ValueError("<field_name>=<value>; expected <expected>")`` unless ``ok``.

    Example:
        >>> require(False, "joint.alpha", 1.5, "in [0, 1]")
        Traceback (most recent call last):
        ...
        ValueError: joint.alpha=1.5; expected in [0, 1]
    """
    if not ok:
        raise ValueError(f"{field_name}={value!r}; expected {expected}")


def check_field(config: object, name: str, ok: bool, expected: str) -> None:
    """Raises ``ValueError("<Class>: <name>=<value>; expected <expected>")`` unless ``ok``.

    Example:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class Budget:
        ...     steps: int = 0
        >>> check_field(Budget(), "steps", Budget().steps > 0, "> 0")
        Traceback (most recent call last):
        ...
        ValueError: Budget: steps=0; expected > 0
    """
    require(ok, f"{type(config).__name__}: {name}", getattr(config, name), expected)
