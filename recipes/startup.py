"""How every recipe starts: the task choice, the typed and checked config, the threads, the
run lock; nothing is written before all of them pass."""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import torch
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from iwvi.config import RunConfig
from iwvi.config.hydra import to_run_config
from iwvi.config_checks import check_run_config
from iwvi.trainers.checkpoint import ensure_writable_dir
from iwvi.utils.runlock import RunLock
from iwvi.utils.threads import ThreadPlan, available_cores, plan_threads
from task_choice import check_task_choice

log = logging.getLogger(__name__)


def parallel_jobs() -> int:
    """How many jobs of this command share the machine: 1 for a single run; in a Hydra
    multirun, the joblib launcher's ``n_jobs`` (``-1``: one per core), and for any other
    launcher (Ray, a cluster) one per core, so that each job plans one thread.

    Example:
        >>> parallel_jobs()  # outside a Hydra job
        1
    """
    if not HydraConfig.initialized():
        return 1
    hydra_cfg = HydraConfig.get()
    if hydra_cfg.mode != RunMode.MULTIRUN:
        return 1
    jobs = hydra_cfg.launcher.get("n_jobs")
    if jobs is None or int(jobs) < 1:
        return available_cores()
    return int(jobs)


@contextmanager
def started(
    cfg: DictConfig,
    check: Callable[[RunConfig], None] | None = None,
    lock_dir: Callable[[RunConfig], str] | None = None,
) -> Iterator[tuple[RunConfig, ThreadPlan]]:
    """The run's config and thread plan, inside the run directory's lock.

    In order: a task config was chosen (:func:`check_task_choice`), the config is typed
    (:func:`to_run_config`) and passes the recipe's own ``check`` and
    :func:`check_run_config` (unknown keys, device, budgets, data sizes), torch's threads
    are set from ``threads`` (:func:`plan_threads`; the job log says what was chosen), and
    the run directory (or ``lock_dir(config)``, the directory a recipe writes to) is locked
    for the run's life (:class:`RunLock`).
    """
    check_task_choice()  # a command that removed the task config must not run the pendulum
    config = to_run_config(cfg)
    if check is not None:
        check(config)
    check_run_config(cfg, config)
    plan = plan_threads(config.threads, parallel_jobs())
    torch.set_num_threads(plan.other)
    log.info(
        "%s; OMP_NUM_THREADS=%s, pid %d",
        plan.describe(),
        os.environ.get("OMP_NUM_THREADS"),
        os.getpid(),
    )
    locked = config.run_dir if lock_dir is None else lock_dir(config)
    with RunLock(ensure_writable_dir(locked)):
        yield config, plan
