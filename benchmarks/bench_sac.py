"""SAC update speed: eager TorchRL ``SACLoss`` vs the planner's fused update (fp32, bf16).

Networks 256×256, batch 256, observation dim 4 and action dim 1 (the cartpole state has
the size of the pendulum's augmented state (s, μ_b, log σ²_b) = 2 + 1 + 1). Each variant
is a full gradient step as the planner takes it: replay sample, gradients, Adam on actor
and critics, ``SoftUpdate``. Blocks of updates are interleaved across variants and the
best block is reported (the machine is shared; the best block is the least disturbed).
Then a short full planner loop (collect + update) is timed in transitions/s.

Run: ``OMP_NUM_THREADS=1 python benchmarks/bench_sac.py``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import time

import torch

from iwvi.planning import SACConfig, SACPlanner
from iwvi.tasks import CartpoleSwingUp, TaskFamilyEnv

VARIANTS = {
    "sacloss (eager, reference)": {"update": "sacloss"},
    "fused fp32": {"update": "fused", "bf16": False},
    "fused bf16": {"update": "fused", "bf16": True},
}


def _planner(num_envs: int = 1, **overrides) -> SACPlanner:
    env = TaskFamilyEnv(CartpoleSwingUp(), batch_size=[num_envs])
    return SACPlanner(env, SACConfig(**overrides))


def update_rates(rounds: int = 8, block: int = 20) -> dict[str, float]:
    """Best-block updates/s of each variant on a replay buffer of random transitions."""
    planners = {}
    for name, overrides in VARIANTS.items():
        planner = _planner(total_transitions=2_048, warmup_transitions=2_048, **overrides)
        planner.train(progress=False)
        planner.update(3)
        planners[name] = planner
    best = dict.fromkeys(planners, 0.0)
    for _ in range(rounds):
        for name, planner in planners.items():
            start = time.thread_time()
            planner.update(block)
            best[name] = max(best[name], block / (time.thread_time() - start))
    return best


def loop_rates(num_envs: int, transitions: int = 1_024) -> dict[str, float]:
    """Transitions/s of the learning phase of a full planner loop (collect + update)."""
    out = {}
    for name, overrides in VARIANTS.items():
        planner = _planner(
            num_envs,
            total_transitions=256 + transitions,
            warmup_transitions=256,
            **overrides,
        )
        planner.train(256, progress=False)
        start = time.thread_time()
        planner.train(transitions, progress=False)
        out[name] = transitions / (time.thread_time() - start)
    return out


def profile_fused(bf16: bool, updates: int = 20, rows: int = 12) -> str:
    """A torch.profiler table of the fused update (self CPU time per op)."""
    from torch.profiler import ProfilerActivity, profile

    planner = _planner(total_transitions=1_024, warmup_transitions=1_024, bf16=bf16)
    planner.train(progress=False)
    planner.update(3)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        planner.update(updates)
    return prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=rows)


def main(argv: list[str] | None = None) -> dict[str, dict[str, float]]:
    """Runs the benchmark, prints tables and returns ``{"updates_per_s", "loop_*"}``."""
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", action="store_true", help="print torch.profiler tables")
    parser.add_argument("--quick", action="store_true", help="fewer, shorter blocks")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    rounds, transitions = (2, 256) if args.quick else (8, 1_024)
    results = {"updates_per_s": update_rates(rounds=rounds)}
    for num_envs in (1, 8):
        results[f"loop_transitions_per_s_B{num_envs}"] = loop_rates(num_envs, transitions)
    ref = results["updates_per_s"]["sacloss (eager, reference)"]
    print("\nSAC update, 256x256, batch 256, obs 4, action 1, torch threads = 1")
    print(f"{'variant':30s} {'updates/s':>10s} {'ratio':>7s}")
    for name, rate in results["updates_per_s"].items():
        print(f"{name:30s} {rate:10.1f} {rate / ref:7.2f}")
    for num_envs in (1, 8):
        key = f"loop_transitions_per_s_B{num_envs}"
        print(f"\nfull planner loop (collect + 1 update per transition), B = {num_envs}")
        print(f"{'variant':30s} {'transitions/s':>14s}")
        for name, rate in results[key].items():
            print(f"{name:30s} {rate:14.1f}")
    if args.profile:
        for bf16 in (False, True):
            print(f"\nprofile of the fused update, bf16={bf16}")
            print(profile_fused(bf16))
    return results


def table_rows(results: dict[str, dict[str, float]]) -> list[dict]:
    """Rows of the suite table: each update variant and planner loop vs eager ``SACLoss``."""
    from benchmarks.common import peak_rss_mb

    reference = "sacloss (eager, reference)"
    rows = []
    for key, unit in [("updates_per_s", "updates/s")] + [
        (f"loop_transitions_per_s_B{b}", f"loop transitions/s, B={b}") for b in (1, 8)
    ]:
        base = results[key][reference]
        for name, rate in results[key].items():
            if name != reference:
                rows.append(
                    {
                        "figure": f"SAC {name} ({unit})",
                        "ours": rate,
                        "baseline": base,
                        "baseline_is": "eager TorchRL SACLoss",
                        "ratio": rate / base,
                        "peak_rss_mb": peak_rss_mb(),
                    }
                )
    return rows


if __name__ == "__main__":
    main()
