"""Bounds for reading results: a uniform-random policy and the oracle, on the runs' tasks.

The oracle is SAC trained in the real task family with the true task parameters appended
to its state (``bounds.oracle_transitions`` transitions; with ``bounds.oracle_best_iterate``
its best checked iterate). Both are evaluated with the same evaluator and evaluation seed as
``joint_opt.py``/``two_stage.py``, so their per-task returns pair with the methods'. The
oracle's training checkpoints every ``checkpoint_every`` transitions to
``oracle_progress.pt``; the same command resumes there after a kill. ``bounds.json`` records
where its numbers come from (``provenance``: commit, config, command, machine) as of the
first start, each resume appended to ``provenance["resumes"]``.

    python recipes/bounds.py task=pendulum seed=0
    python recipes/bounds.py task=pendulum seed=1 bounds.oracle_transitions=300000
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig

from iwvi.config import eval_kwargs, task_family
from iwvi.evaluation.bounds import evaluate_bounds
from iwvi.trainers.checkpoint import load_checkpoint, save_checkpoint
from iwvi.trainers.phases.policy import oracle_settings
from iwvi.trainers.provenance import record_start_file
from startup import started


@hydra.main(config_path="config", config_name="bounds", version_base="1.3")
def main(cfg: DictConfig) -> None:
    with started(cfg) as (config, threads):  # checked config, threads, the run lock
        run_dir = Path(config.run_dir)
        out = run_dir / "bounds.json"
        if out.exists() and not config.overwrite:
            raise FileExistsError(f"{out} exists; choose another run_dir or pass overwrite=true")
        torch.manual_seed(config.seed)
        family = task_family(config)
        sac, objective = oracle_settings(config, family)
        progress_path = run_dir / "oracle_progress.pt"
        resume = load_checkpoint(progress_path) if progress_path.exists() else None
        starts_path = run_dir / "bounds_starts.json"  # where the numbers come from, meanwhile
        provenance = record_start_file(starts_path, config, resumed=resume is not None)
        bounds = evaluate_bounds(
            family,
            eval_kwargs(config),
            random=config.bounds.random,
            oracle_sac=sac,
            progress=config.progress,
            device=config.device,
            objective=objective,
            resume=resume,
            checkpoint=lambda state: save_checkpoint(state, progress_path),
            checkpoint_every=config.checkpoint_every,
            update_threads=threads.update,
        )
        bounds["provenance"] = provenance
        out.write_text(json.dumps(bounds, indent=2))
        progress_path.unlink(missing_ok=True)
        starts_path.unlink()
    print(json.dumps({name: round(b["mean"], 2) for name, b in bounds.items() if "mean" in b}))


if __name__ == "__main__":
    main()
