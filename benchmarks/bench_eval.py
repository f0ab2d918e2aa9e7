"""Real-BAMDP evaluation: 100 tasks in one batched env vs a Python loop over tasks.

The evaluator of every run: a SAC actor (256×256, untrained) on the augmented state
(s, μ_b, log σ²_b), the grid belief updated online from the real transitions, 200 steps.
Ours: the 100 tasks as one batch-100 env. Baseline: the same evaluator called once per task
(batch 1), timed on ``--loop-tasks`` tasks and scaled to 100.

    python -m benchmarks.bench_eval [--loop-tasks 10]
"""

from __future__ import annotations

import argparse
import time

import torch

from benchmarks.common import comparison_row, print_table, setup
from iwvi.config import BeliefConfig
from iwvi.evaluation import evaluate_in_real_bamdp, make_evaluation_env
from iwvi.models import BAMDPModel
from iwvi.planning import make_sac_modules
from iwvi.tasks import ViscousPendulum
from iwvi.trainers import POLICY_OBS_KEYS
from iwvi.trainers.builders import make_belief


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--loop-tasks", type=int, default=10)
    args = parser.parse_args(argv)
    setup()
    torch.manual_seed(0)
    family, model = ViscousPendulum(), BAMDPModel(2, 1)
    belief = make_belief(BeliefConfig(), model.decoder, torch.zeros(1), torch.zeros(1), 200)
    actor = make_sac_modules(make_evaluation_env(family, 1, 0, belief), POLICY_OBS_KEYS).actor
    evaluate_in_real_bamdp(family, actor, belief, num_tasks=2)  # warm-up

    start = time.perf_counter()
    evaluate_in_real_bamdp(family, actor, belief, num_tasks=100, seed=1)
    ours = time.perf_counter() - start

    start = time.perf_counter()
    for m in range(args.loop_tasks):
        evaluate_in_real_bamdp(family, actor, belief, num_tasks=1, seed=100 + m)
    loop = (time.perf_counter() - start) * 100 / args.loop_tasks
    rows = [
        comparison_row(
            "real-BAMDP evaluation, 100 tasks × 200 steps (s)",
            ours,
            loop,
            f"one task at a time (timed on {args.loop_tasks}, ×{100 / args.loop_tasks:g})",
            ratio=loop / ours,
        )
    ]
    print_table(rows, ["figure", "ours", "baseline", "ratio", "baseline_is"])
    return rows


if __name__ == "__main__":
    main()
