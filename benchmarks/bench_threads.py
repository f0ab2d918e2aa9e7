"""Threads for one run: a planning phase at ``threads=1`` against ``threads=auto``, and the
fused update's rate at 1 and at all cores, in one process (wall time: several threads).

A planning phase in the pendulum simulation BAMDP (untrained model, the default grid belief,
the trainer's shapes: B = 8 envs, 256×256 networks, the fused update; objective checks off)
runs from the same seed with one thread everywhere, then with the update threads of
``threads=auto`` (collection stays on one thread), in the precision ``sac.bf16=null`` picks
on this CPU (and compiled where ``sac.compile=null`` compiles; the compile happens before
the timed part). Then the fused update alone, fp32 and bf16 (eager), at 1 thread and at the
update threads of ``threads=auto``. Run it on an otherwise idle machine.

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
from iwvi.planning.update import describe_updates
from iwvi.utils.threads import plan_threads


def phase_seconds(transitions: int, update_threads: int, warmup: int = 2_000) -> tuple[float, str]:
    """Wall seconds of a planning phase's learning part (the warm-up is not timed), and its
    updates' precision (``describe_updates``: "bf16, compiled", "fp32", ...)."""
    torch.manual_seed(0)
    cfg = SACConfig(num_envs=8, warmup_transitions=warmup, total_transitions=warmup + transitions)
    env = sim_env(BAMDPModel(2, 1), 8)
    planner = SACPlanner(env, cfg, obs_keys=OBS_KEYS, update_threads=update_threads)
    planner.train(warmup, progress=False)
    planner.update(1)  # a compiled pass compiles here, before the timed part
    start = time.perf_counter()
    planner.train(transitions, progress=False)
    seconds = time.perf_counter() - start
    return seconds, describe_updates(planner.bf16, planner.learner.compiled)


def update_rate(threads: int, bf16: bool = False, rounds: int = 6, block: int = 20) -> float:
    """Best-block fused updates/s (eager, fp32 or bf16) with ``threads`` torch threads (wall
    time)."""
    planner = _filled_planner(update="fused", bf16=bf16, compile=False)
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
    rows = []
    for bf16 in (False, True):
        one, many = update_rate(1, bf16), update_rate(auto.update, bf16)
        name = f"fused {'bf16' if bf16 else 'fp32'} update, {auto.update} threads (updates/s)"
        rows.append(comparison_row(name, many, one, "1 thread"))
    base, precision = phase_seconds(args.transitions, 1)
    ours, _ = phase_seconds(args.transitions, auto.update)
    rows.append(
        comparison_row(
            f"planning phase, {args.transitions} transitions, {precision}, threads=auto "
            "(transitions/s)",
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
