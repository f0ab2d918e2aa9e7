"""How many torch threads each part of a run uses.

On a small CPU the parts of a run disagree about threads: the SAC update's 256-wide matmuls
gain from a second thread, while env steps, belief updates and model fits (tensors of a few
hundred numbers) lose many times over to the cost of waking the other threads. So a run
gives its gradient updates ``update`` threads and runs everything else on ``other`` (one).
``threads="auto"`` takes the cores this process may use, divided among the jobs a launcher
runs side by side on the machine; a number sets the update threads directly; ``1`` is one
thread everywhere.

Example:
    >>> plan = plan_threads("auto", parallel_jobs=2, cores=2)
    >>> plan.update, plan.other
    (1, 1)
    >>> plan_threads("auto", cores=8).update
    8
    >>> plan_threads("3").describe()
    'threads=3: 3 for the SAC updates, 1 for everything else'
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import torch

__all__ = ["ThreadPlan", "available_cores", "plan_threads", "torch_threads"]


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity; ``os.cpu_count()`` elsewhere)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@dataclass(frozen=True)
class ThreadPlan:
    """Torch threads per part of a run."""

    update: int = 1
    """threads of the SAC gradient updates (the planner's and the oracle's)"""
    other: int = 1
    """threads of everything else (env steps, beliefs, fits, evaluation)"""
    setting: str = "1"
    """the ``threads`` setting it came from"""
    cores: int = 1
    """the cores it was planned for"""
    parallel_jobs: int = 1
    """the jobs sharing those cores"""

    def describe(self) -> str:
        """One line for the job log."""
        line = f"threads={self.setting}: {self.update} for the SAC updates, {self.other} for everything else"
        if self.setting == "auto":
            line += f" ({self.cores} cores, {self.parallel_jobs} job(s) side by side)"
        return line


def plan_threads(
    setting: str | int, parallel_jobs: int = 1, cores: int | None = None
) -> ThreadPlan:
    """The :class:`ThreadPlan` of a ``threads`` setting: ``"auto"`` (the cores divided among
    ``parallel_jobs``) or a positive number of update threads.

    Raises:
        ValueError: naming the setting and what is expected.
    """
    setting = str(setting)
    cores = available_cores() if cores is None else int(cores)
    jobs = max(1, int(parallel_jobs))
    if setting == "auto":
        update = max(1, cores // jobs)
    elif setting.isdigit() and int(setting) > 0:
        update = int(setting)
    else:
        raise ValueError(f"threads={setting!r}; expected 'auto' or a positive integer")
    return ThreadPlan(update=update, other=1, setting=setting, cores=cores, parallel_jobs=jobs)


@contextmanager
def torch_threads(count: int) -> Iterator[None]:
    """Runs the block with ``count`` torch threads, then restores the previous number."""
    previous = torch.get_num_threads()
    if count == previous:
        yield
        return
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(previous)
