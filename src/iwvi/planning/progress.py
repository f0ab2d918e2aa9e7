"""Where a planning call stands, for a resume inside a planning phase: the call's progress
(:class:`TrainProgress`) and the random streams (:func:`rng_state`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch

from iwvi.planning.bookkeeping import IterateSelector, RunningSums

__all__ = ["TrainProgress", "load_rng_state", "rng_state"]


def rng_state(device: torch.device, env: Any = None) -> dict[str, torch.Tensor]:
    """The states of torch's global generator (and, on CUDA, of ``device``'s) and of the
    env's own generator (its ``rng`` attribute, when it has one), for :func:`load_rng_state`.

    Example:
        >>> state = rng_state(torch.device("cpu"))
        >>> a = torch.rand(2)
        >>> load_rng_state(state, torch.device("cpu"))
        >>> torch.equal(a, torch.rand(2))
        True
    """
    state = {"torch": torch.get_rng_state()}
    if device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(device)
    generator = getattr(env, "rng", None)
    if isinstance(generator, torch.Generator):
        state["env"] = generator.get_state()
    return state


def load_rng_state(
    state: Mapping[str, torch.Tensor], device: torch.device, env: Any = None
) -> None:
    """Restores an :func:`rng_state` (the env's generator only if both have one)."""
    torch.set_rng_state(state["torch"])
    if "cuda" in state:
        torch.cuda.set_rng_state(state["cuda"], device)
    generator = getattr(env, "rng", None)
    if "env" in state and isinstance(generator, torch.Generator):
        generator.set_state(state["env"])


@dataclass
class TrainProgress:
    """Where one call of :meth:`~iwvi.planning.SACPlanner.train` stands: its transition
    counts (start, stop, next log, next objective check), its running sums and its checks.
    :meth:`state_dict` holds tensors, numbers and dicts only (a checkpoint of it loads with
    ``weights_only=True``).

    Example:
        >>> progress = TrainProgress.start(0, 100, log_interval=50, check_every=25,
        ...     device=torch.device("cpu"))
        >>> progress.next_check, progress.selector is not None
        (25, True)
        >>> again = TrainProgress.from_state_dict(progress.state_dict(), torch.device("cpu"))
        >>> again.stop, again.next_log
        (100, 50)
    """

    first: int
    """transitions when the call started"""
    stop: int
    """transitions when it stops"""
    next_log: int
    next_check: int
    checked_updates: int
    """the update count at the last check (a check needs updates since)"""
    seconds: float
    """seconds spent before the current process took the call over (0 unless resumed)"""
    sums: RunningSums
    """the call's totals"""
    window: RunningSums
    """the sums since the last log"""
    selector: IterateSelector | None
    """the objective checks (``None``: no checks)"""

    @classmethod
    def start(
        cls,
        transitions: int,
        total: int,
        log_interval: int,
        check_every: int | None,
        device: torch.device,
        updates: int = 0,
    ) -> TrainProgress:
        """A call starting at ``transitions`` for ``total`` more (``check_every``: ``None``
        or 0 for no checks)."""
        return cls(
            first=transitions,
            stop=transitions + total,
            next_log=transitions + log_interval,
            next_check=transitions + (check_every or 0),
            checked_updates=updates,
            seconds=0.0,
            sums=RunningSums(device),
            window=RunningSums(device),
            selector=IterateSelector() if check_every else None,
        )

    def stale(self, patience: int) -> bool:
        """Whether ``patience`` checks in a row have not beaten the best (never for 0)."""
        return (
            bool(patience)
            and self.selector is not None
            and (self.selector.stale_checks >= patience)
        )

    def state_dict(self, seconds: float = 0.0) -> dict[str, Any]:
        """Everything but the device; ``seconds``: time spent so far in this process."""
        return {
            "first": self.first,
            "stop": self.stop,
            "next_log": self.next_log,
            "next_check": self.next_check,
            "checked_updates": self.checked_updates,
            "seconds": self.seconds + seconds,
            "sums": self.sums.state_dict(),
            "window": self.window.state_dict(),
            "selector": None if self.selector is None else self.selector.state_dict(),
        }

    @classmethod
    def from_state_dict(cls, state: Mapping[str, Any], device: torch.device) -> TrainProgress:
        """The progress a :meth:`state_dict` describes, its sums on ``device``."""
        sums, window = RunningSums(device), RunningSums(device)
        sums.load_state_dict(state["sums"])
        window.load_state_dict(state["window"])
        selector = None
        if state["selector"] is not None:
            selector = IterateSelector()
            selector.load_state_dict(state["selector"])
        counts = ("first", "stop", "next_log", "next_check", "checked_updates")
        return cls(
            **{key: int(state[key]) for key in counts},
            seconds=float(state["seconds"]),
            sums=sums,
            window=window,
            selector=selector,
        )
