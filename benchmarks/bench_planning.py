"""A planning phase on a device: SAC in the pendulum simulation BAMDP (untrained model, the
default grid belief, the trainer's shapes: B = 8 envs, 256×256 networks, the fused update;
objective checks off), its learning part timed in transitions/s against the same phase on
the CPU at one thread, in one run. On CUDA the update is a replayed CUDA graph
(``sac.cuda_graph``); on the CPU both rows are the same path.

    python -m benchmarks planning --device cuda    # through the suite runner
    python -m benchmarks.bench_planning --device cuda --transitions 10000
"""

from __future__ import annotations

import argparse
import time

import torch

from benchmarks.bench_objective import NUM_TASKS, OBS_KEYS
from benchmarks.common import comparison_row, print_table, setup
from iwvi.config import BeliefConfig
from iwvi.envs import LearnedBAMDP, SimulationBAMDPEnv
from iwvi.models import BAMDPModel
from iwvi.planning import SACConfig, SACPlanner
from iwvi.tasks import ViscousPendulum
from iwvi.trainers.builders import make_belief


def phase_rate(device: str, transitions: int, warmup: int = 2_000) -> float:
    """Transitions/s of a planning phase's learning part on ``device`` (warm-up untimed)."""
    torch.manual_seed(0)
    model = BAMDPModel(2, 1).to(device)
    gen = torch.Generator().manual_seed(0)
    loc = torch.randn(NUM_TASKS, 1, generator=gen).to(device)
    log_var = torch.full((NUM_TASKS, 1), -6.0, device=device)
    zero = torch.zeros(1, device=device)
    belief = make_belief(BeliefConfig(), model.decoder, zero, zero, 200)
    bound = torch.tensor([300.0, 40.0], device=device)
    bamdp = LearnedBAMDP(ViscousPendulum(), model, loc, log_var, belief, bound)
    env = SimulationBAMDPEnv(bamdp, batch_size=[8], device=device)
    cfg = SACConfig(num_envs=8, warmup_transitions=warmup, total_transitions=warmup + transitions)
    planner = SACPlanner(env, cfg, obs_keys=OBS_KEYS)
    planner.train(warmup, progress=False)
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    start = time.perf_counter()
    planner.train(transitions, progress=False)
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    return transitions / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--transitions", type=int, default=10_000)
    args = parser.parse_args(argv)
    setup()
    ours = phase_rate(args.device, args.transitions)
    base = phase_rate("cpu", args.transitions) if args.device != "cpu" else ours
    rows = [
        comparison_row(
            f"planning phase on {args.device}, {args.transitions} transitions (transitions/s)",
            ours,
            base,
            "the same phase on the CPU, one thread",
        )
    ]
    print_table(rows, ["figure", "ours", "baseline", "ratio", "baseline_is"])
    return rows


if __name__ == "__main__":
    torch.set_num_threads(1)
    main()
