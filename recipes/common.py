"""What the recipes share: the run's logger and its printed summary."""

from __future__ import annotations

import json
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from iwvi.config import RunConfig
from iwvi.utils import make_logger


def make_run_logger(config: RunConfig, run_dir: Path, cfg: DictConfig, exp_name: str | None = None):
    """The run's torchrl logger (``None`` for ``logger.backend=none``), its hparams logged;
    ``exp_name`` defaults to ``<name>_<task>_seed<seed>``."""
    logger = make_logger(
        config.logger.backend,
        run_dir,
        exp_name or f"{config.name}_{config.task}_seed{config.seed}",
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
    iterations = results.get("iterations", {})
    if len(iterations) > 2 or "stopped" in results:  # K > 2: each iteration's return and MM step
        summary["iterations"] = {
            k: {
                "return": it["eval"]["mean"],
                "mm": None if "mm" not in it else ("new" if it["mm"]["accepted"] else "kept"),
            }
            for k, it in iterations.items()
            if "eval" in it
        }
    if "stopped" in results:
        summary["stopped"] = results["stopped"]
    print(json.dumps(summary, indent=2))
    print(f"results: {run_dir / 'results.json'}")
