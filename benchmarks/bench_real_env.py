"""Real-BAMDP env throughput: the batched TorchRL env vs a Python loop of gymnasium envs.

python benchmarks/bench_real_env.py
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

import iwvi.tasks  # noqa: F401  (registers the gymnasium ids)
from benchmarks.common import best_rate, comparison_row, print_table, setup
from iwvi.tasks import TaskFamilyEnv, make_family

GYM_ID = {"pendulum": "iwvi/ViscousPendulum-v0", "cartpole": "iwvi/CartpoleSwingUp-v0"}


def batched_rate(task: str, batch: int) -> float:
    env = TaskFamilyEnv(make_family(task), batch_size=[batch])
    env.set_seed(0)
    td = env.reset()
    action = env.action_spec.rand()

    def run() -> int:
        nonlocal td
        for _ in range(50):
            td["action"] = action
            _, td = env.step_and_maybe_reset(td)
        return 50 * batch

    return best_rate(run)


def gym_loop_rate(task: str, batch: int) -> float:
    envs = [gym.make(GYM_ID[task]).unwrapped for _ in range(batch)]
    for i, e in enumerate(envs):
        e.reset(seed=i)
    action = np.zeros(1, dtype=np.float32)

    def run() -> int:
        for e in envs:
            _, _, _, truncated, _ = e.step(action)
            if truncated:
                e.reset()
        return batch

    return best_rate(run)


def main(argv: list[str] | None = None) -> list[dict]:
    setup()
    rows = []
    for task in ("pendulum", "cartpole"):
        for batch in (1, 1024):
            ours = batched_rate(task, batch)
            base = gym_loop_rate(task, batch)
            rows.append(
                comparison_row(
                    f"real env {task} B={batch} (transitions/s)",
                    ours,
                    base,
                    f"{batch} gymnasium envs in a Python loop",
                )
            )
    print_table(rows, ["figure", "ours", "baseline", "ratio", "baseline_is"])
    return rows


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
