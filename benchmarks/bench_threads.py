"""Threads for one run: a planning phase at ``threads=1`` against ``threads=auto``, and the
fused update's rate at 1 and at all cores, in one process (wall time: several threads).

A planning phase in the pendulum simulation BAMDP (untrained model, the default grid belief,
the trainer's shapes: B = 8 envs, 256×256 networks, the fused update; objective checks off)
runs from the same seed with one thread everywhere, then with the update threads of
``threads=auto`` (collection stays on one thread). Run it on an otherwise idle machine.

    python -m benchmarks.bench_threads [--transitions 20000]
"""

from __future__ import annotations

import argparse
import time

import torch

from benchmarks.bench_objective import OBS_KEYS, sim_env
from benchmarks.bench_sac import _filled_planner
from benchmarks.common import comparison_row, print_table, setup
from iwvi.models import BAMDPModel
from iwvi.planning import SACConfig, SACPlanner
from iwvi.utils.threads import plan_threads


def phase_seconds(transitions: int, update_threads: int, warmup: int = 2_000) -> float:
    """Wall seconds of a planning phase's learning part (the warm-up is not timed)."""
    torch.manual_seed(0)
    cfg = SACConfig(num_envs=8, warmup_transitions=warmup, total_transitions=warmup + transitions)
    env = sim_env(BAMDPModel(2, 1), 8)
    planner = SACPlanner(env, cfg, obs_keys=OBS_KEYS, update_threads=update_threads)
    planner.train(warmup, progress=False)
    start = time.perf_counter()
    planner.train(transitions, progress=False)
    return time.perf_counter() - start


def update_rate(threads: int, rounds: int = 6, block: int = 20) -> float:
    """Best-block fused fp32 updates/s with ``threads`` torch threads (wall time)."""
    planner = _filled_planner(update="fused", bf16=False)
    planner.update_threads = threads
    best = 0.0
    for _ in range(rounds):
        start = time.perf_counter()
        planner.update(block)
        best = max(best, block / (time.perf_counter() - start))
    return best


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--transitions", type=int, default=20_000)
    args = parser.parse_args(argv)
    setup()
    auto = plan_threads("auto")
    one, many = update_rate(1), update_rate(auto.update)
    rows = [
        comparison_row(
            f"fused fp32 update, {auto.update} threads (updates/s)", many, one, "1 thread"
        )
    ]
    base = phase_seconds(args.transitions, 1)
    ours = phase_seconds(args.transitions, auto.update)
    rows.append(
        comparison_row(
            f"planning phase, {args.transitions} transitions, threads=auto (transitions/s)",
            args.transitions / ours,
            args.transitions / base,
            f"threads=1 ({auto.describe()})",
        )
    )
    print_table(rows, ["figure", "ours", "baseline", "ratio", "baseline_is"])
    return rows


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
