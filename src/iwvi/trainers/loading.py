"""A finished (or interrupted) run, read back from its directory for analysis."""

from __future__ import annotations

from pathlib import Path

from omegaconf import OmegaConf

from iwvi.config import RunConfig
from iwvi.config.hydra import to_run_config
from iwvi.tasks.base import TaskFamily
from iwvi.trainers.checkpoint import load_checkpoint
from iwvi.trainers.context import make_run_state
from iwvi.trainers.run_dir import make_offline_data
from iwvi.trainers.state import RunState

__all__ = ["load_run", "load_run_config"]


def load_run_config(run_dir: str | Path) -> RunConfig:
    """The typed config of the run saved in ``run_dir/run_config.yaml`` (fields added since
    it was saved take today's defaults).

    Example:
        >>> load_run_config("no/such/run")
        Traceback (most recent call last):
        ...
        FileNotFoundError: no/such/run: no run_config.yaml; expected a run directory of recipes/joint_opt.py
    """
    path = Path(run_dir) / "run_config.yaml"
    if not path.is_file():
        raise FileNotFoundError(
            f"{run_dir}: no run_config.yaml; expected a run directory of recipes/joint_opt.py"
        )
    return to_run_config(OmegaConf.merge(OmegaConf.structured(RunConfig), OmegaConf.load(path)))


def load_run(run_dir: str | Path) -> tuple[RunConfig, TaskFamily, RunState]:
    """The config, task family and run state of the last checkpoint in ``run_dir``.

    Reads ``run_config.yaml`` (fields a run saved before they existed take today's
    defaults), the offline dataset (``data.path`` or the directory's ``offline_data/``)
    and ``checkpoint.pt`` (checksummed, data only); writes nothing. The state holds the
    agent the run ended with (or the last finished phase's, for an interrupted run).

    Example:
        >>> load_run("no/such/run")
        Traceback (most recent call last):
        ...
        FileNotFoundError: no/such/run: no run_config.yaml; expected a run directory of recipes/joint_opt.py
    """
    run_dir = Path(run_dir)
    for name in ("run_config.yaml", "checkpoint.pt"):
        if not (run_dir / name).is_file():
            raise FileNotFoundError(
                f"{run_dir}: no {name}; expected a run directory of recipes/joint_opt.py"
            )
    config = load_run_config(run_dir)
    if not config.data.path and not (run_dir / "offline_data").exists():
        raise FileNotFoundError(f"{run_dir}: no offline_data/ and no data.path in its config")
    family, data = make_offline_data(config, run_dir)
    state = make_run_state(config, family, data)
    state.load_state_dict(load_checkpoint(run_dir / "checkpoint.pt"))
    return config, family, state
