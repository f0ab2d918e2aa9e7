"""The MuJoCo real env at B tasks: ``MujocoFamily`` (one ``mujoco.rollout`` call over per-task
models) against B gymnasium ``HalfCheetah-v5`` envs stepped in a Python loop, and against
gymnasium's ``SyncVectorEnv`` of the same B envs, in one run (transitions/s, each of 5
physics substeps).

python -m benchmarks.bench_mujoco [--batch 100]
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch

from benchmarks.common import best_rate, comparison_row, print_table, setup
from iwvi.tasks import TaskFamilyEnv
from iwvi.tasks.mujoco import HalfCheetahMassDamping

STEPS = 20


def family_rate(batch: int) -> float:
    env = TaskFamilyEnv(HalfCheetahMassDamping(), batch_size=[batch])
    env.set_seed(0)
    td = env.reset()
    generator = torch.Generator().manual_seed(0)

    def run() -> int:
        nonlocal td
        for _ in range(STEPS):
            td["action"] = 2 * torch.rand(batch, 6, generator=generator) - 1
            _, td = env.step_and_maybe_reset(td)
        return STEPS * batch

    return best_rate(run)


def loop_rate(batch: int) -> float:
    envs = [gym.make("HalfCheetah-v5") for _ in range(batch)]
    for seed, env in enumerate(envs):
        env.reset(seed=seed)
    rng = np.random.default_rng(0)

    def run() -> int:
        for _ in range(STEPS):
            for env, action in zip(envs, rng.uniform(-1, 1, (batch, 6)), strict=True):
                env.step(action)
        return STEPS * batch

    return best_rate(run)


def vector_rate(batch: int) -> float:
    envs = gym.vector.SyncVectorEnv([lambda: gym.make("HalfCheetah-v5") for _ in range(batch)])
    envs.reset(seed=0)
    rng = np.random.default_rng(0)

    def run() -> int:
        for _ in range(STEPS):
            envs.step(rng.uniform(-1, 1, (batch, 6)))
        return STEPS * batch

    return best_rate(run)


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=100)
    args = parser.parse_args(argv)
    setup()
    batch = args.batch
    ours = family_rate(batch)
    rows = [
        comparison_row(
            f"MuJoCo HalfCheetah family B={batch} (transitions/s)",
            ours,
            loop_rate(batch),
            f"{batch} gymnasium HalfCheetah-v5 envs in a Python loop",
        ),
        comparison_row(
            f"MuJoCo HalfCheetah family B={batch} (transitions/s)",
            ours,
            vector_rate(batch),
            f"gymnasium SyncVectorEnv of {batch} HalfCheetah-v5 envs",
        ),
    ]
    print_table(rows, ["figure", "ours", "baseline", "ratio", "baseline_is"])
    return rows


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
