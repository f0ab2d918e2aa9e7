"""Simulation-BAMDP throughput with the belief update, vs the per-step brute-force belief.

The simulation env steps B envs with the default belief updater (grid posterior); the
baseline is the authors' way of updating the belief — a fresh optimisation of the
variational objective over the whole history at every step — at B = 1.

    python benchmarks/bench_sim_env.py [--batches 1,256,1024,4096]
"""

from __future__ import annotations

import argparse
import time

import torch
from torchrl.envs.utils import RandomPolicy

from benchmarks.belief_reference import BruteForceBelief
from benchmarks.common import peak_rss_mb, print_table, setup
from iwvi.config import BeliefConfig
from iwvi.envs import LearnedBAMDP, SimulationBAMDPEnv
from iwvi.models import BAMDPModel
from iwvi.tasks import ViscousPendulum
from iwvi.trainers.builders import make_belief


def sim_env(batch: int, belief) -> SimulationBAMDPEnv:
    torch.manual_seed(0)
    bamdp = LearnedBAMDP(
        ViscousPendulum(),
        MODEL,
        torch.randn(100, 1),
        torch.full((100, 1), -6.0),
        belief,
        torch.tensor([300.0, 40.0]),
    )
    return SimulationBAMDPEnv(bamdp, batch_size=[batch])


def rate(env: SimulationBAMDPEnv, steps: int) -> float:
    policy = RandomPolicy(env.action_spec)
    env.rollout(3, policy)  # warm up
    start = time.perf_counter()
    env.rollout(steps, policy, break_when_any_done=False)
    return env.batch_size[0] * steps / (time.perf_counter() - start)


MODEL = BAMDPModel(2, 1)


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser()
    parser.add_argument("--batches", default="1,256,1024,4096")
    parser.add_argument("--brute-force-steps", type=int, default=20)
    args = parser.parse_args(argv)
    setup()
    prior = (torch.zeros(1), torch.zeros(1))
    brute = rate(sim_env(1, BruteForceBelief(MODEL.decoder, *prior)), args.brute_force_steps)
    rows = []
    for batch in (int(b) for b in args.batches.split(",")):
        belief = make_belief(BeliefConfig(), MODEL.decoder, *prior, horizon=200)
        ours = rate(sim_env(batch, belief), 200 if batch <= 1024 else 50)
        rows.append(
            {
                "figure": f"sim env + grid belief, B={batch} (transitions/s)",
                "ours": ours,
                "baseline": brute,
                "baseline_is": "brute-force belief, B=1",
                "ratio": ours / brute,
                "peak_rss_mb": peak_rss_mb(),
            }
        )
    print_table(rows, ["figure", "ours", "baseline", "ratio", "baseline_is", "peak_rss_mb"])
    return rows


if __name__ == "__main__":
    main()
