"""What a run's phases need of a planner: the :class:`Planner` protocol.

:class:`~iwvi.planning.SACPlanner` is the run's planner; any object with these members can
replace it (``RunContext(planner=...)``), e.g. another TorchRL algorithm in the simulation
BAMDP. The phases use nothing else of it.

Example:
    >>> from iwvi.planning import SACConfig, SACPlanner
    >>> from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
    >>> planner = SACPlanner(TaskFamilyEnv(ViscousPendulum(), [2]), SACConfig(hidden=(8,)))
    >>> isinstance(planner, Planner)
    True
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Protocol, runtime_checkable

from tensordict.nn import TensorDictModuleBase

__all__ = ["Planner"]


@runtime_checkable
class Planner(Protocol):
    """A policy optimiser in an env, as the planning phase drives it.

    The phase calls :meth:`train` once (after :meth:`load_phase_state` when it resumes from
    a checkpoint taken inside it), then reads :attr:`policy`, :meth:`warm_start_state` (what
    the run keeps as ``state.policy_state``) and :meth:`report`.
    """

    transitions: int
    """Env transitions collected so far."""

    @property
    def policy(self) -> TensorDictModuleBase:
        """The planned policy (reads the env's observation keys, writes ``"action"``)."""

    def train(
        self,
        progress: bool = True,
        *,
        checkpoint: Callable[[dict[str, Any]], None] | None = None,
        checkpoint_every: int = 0,
    ) -> dict[str, float]:
        """Plans; calls ``checkpoint(phase_state)`` every ``checkpoint_every`` transitions.
        Returns scalars for the record, ``"transitions"`` among them."""

    def warm_start_state(self) -> dict[str, Any]:
        """A copy of what a later planner starts from (tensors, numbers, dicts only)."""

    def load_phase_state(self, state: Mapping[str, Any]) -> None:
        """Takes over a ``train`` call interrupted after ``checkpoint(state)``."""

    def report(self) -> dict[str, Any]:
        """What the last ``train`` call leaves for the run's records: ``"phase"`` (entries of
        the phase's record, e.g. ``bf16``, ``diverged_steps``, ``non_finite_steps``) and,
        where the planner chose among checked iterates, ``"objective"`` (``"checks"`` and the
        ``"kept"`` one, as dicts)."""
