"""Offline-RL peers beside iwvi: TD3+BC, IQL, CQL or behaviour cloning, trained on a run's
own offline dataset and evaluated on that run's evaluation tasks (the same evaluator,
seed, γ and per-task returns as the main job).

    python recipes/baselines.py task=halfcheetah seed=0 algo=td3bc
    python recipes/baselines.py run_dir=runs/joint/halfcheetah/seed0 algo=iql context=belief
    python recipes/baselines.py task=pendulum algo=cql peer.gradient_steps=10000

``context=none`` sees the state alone; ``context=belief`` the state and the online belief
that the run's model gives along each offline episode's prefix (the run's checkpoint, or
the main job's plain model fitted in ``<run_dir>/peers/model``). Writes
``<run_dir>/peers/<algo>-<context>/results.json``: the last evaluation (never the best),
every evaluation's return, the random policy's return on the same tasks, the paired
differences against the run's two-stage and joint policies, and the provenance. A rerun of
the same command resumes at the last evaluation.
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
from omegaconf import DictConfig

from common import make_run_logger
from iwvi.config.hydra import settings
from iwvi.peers.run import open_main_run, run_peer
from startup import started


def peer_dir(config) -> str:
    """Where the peer writes (and which directory its run locks)."""
    return str(Path(config.run_dir) / "peers" / config.peer_name)


@hydra.main(config_path="config", config_name="baselines", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    with started(cfg, lock_dir=peer_dir) as (config, threads):
        run = open_main_run(config, settings(cfg))  # the main job's config, data and tasks
        out = Path(peer_dir(config))
        name = f"peer_{config.peer_name}_{run.config.task}_seed{run.config.seed}"
        logger = make_run_logger(config, out, cfg, exp_name=name)  # resumes with the peer
        results = run_peer(config, run, threads, logger)
    summary = {k: results[k] for k in ("peer", "task", "seed", "return", "train_seconds")}
    summary["random"] = results["random"]["mean"]
    summary["paired"] = results["paired"]
    print(json.dumps(summary, indent=2))
    print(f"results: {out / 'results.json'}")
    return results


if __name__ == "__main__":
    main()
