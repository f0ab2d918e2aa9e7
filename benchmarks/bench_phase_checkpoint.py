"""Cost of the checkpoints a planning phase writes while it runs, as a share of the phase.

A short SAC phase in the pendulum simulation BAMDP (untrained model, default grid belief,
the trainer's shapes: B = 8 envs, 256×256 networks, the fused update, a 100k replay buffer)
hands its progress to a callback every ``--every`` transitions; the callback writes it with
:func:`iwvi.trainers.checkpoint.save_checkpoint` (SHA-256 header, fsync, atomic rename),
the way the trainer does. The write time per checkpoint and the phase's time per transition
give the share of the checkpoints in a default phase (``SACConfig().total_transitions``
with ``RunConfig().checkpoint_every``).

    python -m benchmarks.bench_phase_checkpoint [--transitions 512 --every 256]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from benchmarks.bench_objective import OBS_KEYS, sim_env
from benchmarks.common import peak_rss_mb, setup
from iwvi.config import RunConfig
from iwvi.models import BAMDPModel
from iwvi.planning import SACConfig, SACPlanner
from iwvi.trainers.checkpoint import save_checkpoint


def main(argv: list[str] | None = None) -> dict[str, float]:
    """Runs the benchmark, prints the rows and returns the measured figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--transitions", type=int, default=512)
    parser.add_argument("--every", type=int, default=256)
    args = parser.parse_args(argv)
    if not 0 < args.every < args.transitions:
        parser.error(f"--every={args.every}; expected in (0, --transitions={args.transitions})")
    setup()
    torch.manual_seed(0)
    warmup = 256
    cfg = SACConfig(num_envs=8, warmup_transitions=warmup, check_every=0)
    planner = SACPlanner(sim_env(BAMDPModel(2, 1), 8), cfg, obs_keys=OBS_KEYS)
    planner.train(warmup, progress=False)  # fills the buffer's storage; not timed
    writes: list[float] = []
    with tempfile.TemporaryDirectory() as scratch:
        path = Path(scratch) / "checkpoint.pt"

        def write(progress: dict) -> None:
            start = time.perf_counter()
            save_checkpoint({"phase_progress": {"planner": progress}}, path)
            writes.append(time.perf_counter() - start)

        start = time.thread_time()
        planner.train(args.transitions, False, checkpoint=write, checkpoint_every=args.every)
        phase = time.thread_time() - start
        size_mb = path.stat().st_size / 1e6
    per_write = sum(writes) / len(writes)
    per_transition = (phase - sum(writes)) / args.transitions  # thread time: the writes' CPU
    total, every = SACConfig().total_transitions, RunConfig().checkpoint_every
    default_writes = -(-total // every) - 1  # none at the phase's end (the trainer's own)
    share = default_writes * per_write / (total * per_transition)
    out = {
        "seconds_per_write": per_write,
        "checkpoint_mb": size_mb,
        "planning_s_per_transition": per_transition,
        "default_writes": default_writes,
        "default_share": share,
    }
    print(f"\nplanning checkpoints: B=8, 256x256, replay capacity {cfg.buffer_capacity}")
    print(f"one write: {per_write:.3f} s ({size_mb:.1f} MB); {len(writes)} writes measured")
    print(f"planning: {1 / per_transition:.1f} transitions/s")
    print(
        f"default phase ({total} transitions, a checkpoint every {every}: "
        f"{default_writes} writes): {share:.3%} of it"
    )
    return out


def table_rows(result: dict[str, float]) -> list[dict]:
    """One row: the checkpoints' share of a default planning phase (lower is better)."""
    return [
        {
            "figure": "checkpoints inside a default SAC phase, share of the phase",
            "ours": result["default_writes"] * result["seconds_per_write"],
            "baseline": SACConfig().total_transitions * result["planning_s_per_transition"],
            "baseline_is": "the phase's planning time (s), same run",
            "ratio": result["default_share"],
            "peak_rss_mb": peak_rss_mb(),
        }
    ]


if __name__ == "__main__":
    main()
