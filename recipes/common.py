"""What the recipes share: the typed config from Hydra's, the run's logger, its summary."""

from __future__ import annotations

import json
from dataclasses import is_dataclass
from pathlib import Path

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from iwvi.config import RunConfig
from iwvi.utils import make_logger

ConfigStore.instance().store(name="run_schema", node=RunConfig)


def to_run_config(cfg: DictConfig) -> RunConfig:
    """The typed config, checked by the dataclasses before any work starts.

    A bad value fails here, before the run directory, the logger or the data exist, with
    the config section named: ``ValueError: vae_fit: FitConfig: patience=0; expected > 0``.
    """
    try:
        return OmegaConf.to_object(cfg)
    except ValueError as err:
        section = failing_section(cfg)
        if isinstance(err, OmegaConfBaseException) or section is None:
            raise  # OmegaConf's own errors carry full_key; top-level ones need no prefix
        raise ValueError(f"{section}: {err}") from None


def failing_section(cfg: DictConfig, prefix: str = "") -> str | None:
    """The deepest config section whose dataclass check fails (``penalty.fit``), if any."""
    for key in cfg:
        node = cfg[key]
        if not isinstance(node, DictConfig) or not is_dataclass(OmegaConf.get_type(node)):
            continue
        try:
            OmegaConf.to_object(node)
        except ValueError:
            return failing_section(node, f"{prefix}{key}.") or f"{prefix}{key}"
    return None


def settings(cfg: DictConfig) -> dict:
    """The run's config as a plain, resolved dict (what ``run_config.yaml`` records)."""
    return OmegaConf.to_container(cfg, resolve=True)


def make_run_logger(config: RunConfig, run_dir: Path, cfg: DictConfig):
    """The run's torchrl logger (``None`` for ``logger.backend=none``), its hparams logged."""
    logger = make_logger(
        config.logger.backend,
        run_dir,
        f"{config.name}_{config.task}_seed{config.seed}",
        project=config.logger.project,
        mode=config.logger.mode,
        resume=(run_dir / "checkpoint.pt").exists(),  # a rerun that resumes: the same wandb run
    )
    if logger is not None:
        logger.log_hparams(OmegaConf.to_container(cfg, resolve=True))
    return logger


def print_summary(results: dict, run_dir: Path) -> None:
    """The returns, the paired difference and the bounds as JSON on stdout."""
    summary = {
        k: results[k]
        for k in ("two_stage_return", "joint_return", "paired_difference", "total_seconds")
        if k in results
    }
    summary["bounds"] = {k: v["mean"] for k, v in results.get("bounds", {}).items()}
    print(json.dumps(summary, indent=2))
    print(f"results: {run_dir / 'results.json'}")
