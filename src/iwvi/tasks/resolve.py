"""Finding a user's task family by import path or by installed entry point.

``"my_module:MyFamily"`` names the class ``MyFamily`` of the module ``my_module``. The module
is imported as Python would (``PYTHONPATH``, installed packages) and, failing that, looked up
in the working directory, so ``python recipes/joint_opt.py task=custom
family=my_module:MyFamily`` works from the directory that holds ``my_module.py``. Nothing is
added to ``sys.path``: a module found in the working directory is loaded on its own (a
sibling module it imports must be importable too, e.g. with ``PYTHONPATH=.``).

Installed packages can declare families under the entry-point group ``iwvi.task_families``
(``[project.entry-points."iwvi.task_families"] spring = "my_pkg.spring:SpringMass"`` in their
``pyproject.toml``); each name then works wherever a registered name does.

Example:
    >>> load_family_class("iwvi.tasks.cartpole:CartpoleSwingUp").__name__
    'CartpoleSwingUp'
    >>> load_family_class("no.such:Thing")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    iwvi.tasks.resolve.UnknownFamilyError: family='no.such:Thing': no module 'no' ...
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import os
import sys
from collections.abc import Sequence
from importlib.machinery import PathFinder
from importlib.metadata import entry_points
from types import ModuleType

from iwvi.tasks.base import TaskFamily

__all__ = ["ENTRY_POINT_GROUP", "UnknownFamilyError", "entry_point_families", "load_family_class"]

ENTRY_POINT_GROUP = "iwvi.task_families"
"""Entry-point group under which installed packages declare task families."""


class UnknownFamilyError(ValueError):
    """A task family name or import path that does not resolve to a ``TaskFamily`` class."""


def entry_point_families() -> dict[str, str]:
    """``name → "module:Class"`` of every installed entry point of :data:`ENTRY_POINT_GROUP`.

    Example:
        >>> isinstance(entry_point_families(), dict)
        True
    """
    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}


def load_family_class(path: str, available: Sequence[str] = ()) -> type[TaskFamily]:
    """The ``TaskFamily`` subclass at the import path ``"module:Class"``.

    Args:
        path: ``"package.module:Class"`` (``Class`` may be dotted: ``"mod:Outer.Inner"``).
        available: family names to list in the error message.

    Raises:
        UnknownFamilyError: the path is malformed, the module or the attribute does not
            exist, or the attribute is not a concrete ``TaskFamily`` subclass; the message
            names what was given and what is available.
    """
    hint = f"; registered families: {list(available)}" if available else ""
    module_name, sep, attr = path.partition(":")
    if not sep or not module_name or not attr:
        raise UnknownFamilyError(
            f"family={path!r}: expected an import path 'module:Class' "
            f"(e.g. 'my_module:MyFamily'){hint}"
        )
    module = _import(module_name, path, hint)
    target = module
    for part in attr.split("."):
        if not hasattr(target, part):
            families = _families_in(module)
            raise UnknownFamilyError(
                f"family={path!r}: module {module_name!r} ({getattr(module, '__file__', '?')}) "
                f"has no attribute {attr!r}; the TaskFamily classes it defines: {families}{hint}"
            )
        target = getattr(target, part)
    if not (isinstance(target, type) and issubclass(target, TaskFamily)):
        raise UnknownFamilyError(
            f"family={path!r} is {target!r}; expected a subclass of iwvi.tasks.TaskFamily"
        )
    if inspect.isabstract(target):
        missing = sorted(target.__abstractmethods__)
        raise UnknownFamilyError(
            f"family={path!r}: {target.__name__} is abstract (it lacks {missing}); "
            "expected a TaskFamily that implements dynamics, reward and sample_initial_state"
        )
    return target


def _import(module_name: str, path: str, hint: str) -> ModuleType:
    top = module_name.split(".")[0]
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        if err.name != top:  # the module exists but something it imports does not
            raise
    cwd = os.getcwd()
    spec = PathFinder.find_spec(top, [cwd])
    if spec is None or spec.loader is None:
        raise UnknownFamilyError(
            f"family={path!r}: no module {top!r} in the working directory {cwd} or on "
            f"sys.path (PYTHONPATH){hint}"
        )
    module = importlib.util.module_from_spec(spec)
    sys.modules[top] = module  # so that the module's own imports and pickles find it
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[top]
        raise
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        raise UnknownFamilyError(
            f"family={path!r}: {top!r} was found in {cwd}, but not {module_name!r}{hint}"
        ) from err


def _families_in(module: ModuleType) -> list[str]:
    return sorted(
        name
        for name, value in vars(module).items()
        if isinstance(value, type)
        and issubclass(value, TaskFamily)
        and value is not TaskFamily
        and not inspect.isabstract(value)
    )
