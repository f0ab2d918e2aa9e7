"""SAC update speed: eager TorchRL ``SACLoss`` vs the planner's fused update (fp32, bf16).

Networks 256×256, batch 256, observation dim 4 and action dim 1 (the cartpole state has
the size of the pendulum's augmented state (s, μ_b, log σ²_b) = 2 + 1 + 1). Each variant
is a full gradient step as the planner takes it: replay sample, gradients, Adam on actor
and critics, ``SoftUpdate``. Blocks of updates are interleaved across variants and the
best block is reported (the machine is shared; the best block is the least disturbed).
Then a short full planner loop (collect + update) is timed in transitions/s, and a roofline
line puts each fused update (fp32 and bf16, eager and compiled: ``SACConfig(compile=True)``)
beside this core's own matmul rate in its precision: its FLOPs (counted by
``torch.utils.flop_counter``), its GFLOP/s, and the GFLOP/s of dense matmuls of the planner's
layer shape, measured in the same process. ``narrow_orientation`` times the
fused fp32 update with the narrow products (the first layer's weight and input gradients)
in the transposed orientation against the plain one, interleaved in one process.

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
    "fused fp32": {"update": "fused", "bf16": False, "compile": False},
    "fused fp32 compiled": {"update": "fused", "bf16": False, "compile": True},
    "fused bf16": {"update": "fused", "bf16": True, "compile": False},
    "fused bf16 compiled": {"update": "fused", "bf16": True, "compile": True},
}


ROOFLINES = {
    "roofline": {"bf16": False, "compile": False},
    "roofline_compiled": {"bf16": False, "compile": True},
    "roofline_bf16": {"bf16": True, "compile": False},
    "roofline_bf16_compiled": {"bf16": True, "compile": True},
}


def _planner(num_envs: int = 1, **overrides) -> SACPlanner:
    env = TaskFamilyEnv(CartpoleSwingUp(), batch_size=[num_envs])
    return SACPlanner(env, SACConfig(**overrides))


def _filled_planner(transitions: int = 2_048, **overrides) -> SACPlanner:
    """A planner whose replay buffer holds ``transitions`` random transitions, updates warm."""
    planner = _planner(total_transitions=transitions, warmup_transitions=transitions, **overrides)
    planner.train(progress=False)
    planner.update(3)
    return planner


def update_rates(rounds: int = 8, block: int = 20) -> dict[str, float]:
    """Best-block updates/s of each variant on a replay buffer of random transitions."""
    planners = {name: _filled_planner(**overrides) for name, overrides in VARIANTS.items()}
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
        planner.update(3)  # a compiled pass compiles here, outside the timed loop
        start = time.thread_time()
        planner.train(transitions, progress=False)
        out[name] = transitions / (time.thread_time() - start)
    return out


def roofline(
    rounds: int = 5, block: int = 10, bf16: bool = False, compile: bool = False
) -> dict[str, float]:
    """The fused update against this core's dense matmul rate of its precision, in one process.

    Returns ``gflop_per_update`` (counted), ``update_gflops`` (best block),
    ``matmul_gflops`` (best block of ``[512, 256] @ [256, 256]``, the planner's largest layer
    product), ``fraction`` (= update / matmul) and ``floor_updates_per_s`` (the update rate
    if every FLOP ran at the matmul rate).
    """
    from torch.utils.flop_counter import FlopCounterMode

    planner, counted = (_filled_planner(bf16=bf16, compile=c) for c in (compile, False))
    with FlopCounterMode(display=False) as counter:
        counted.update(1)  # the same FLOPs as the compiled pass, counted in the eager one
    flops = counter.get_total_flops()
    dtype = torch.bfloat16 if bf16 else torch.float32
    a, b = torch.randn(512, 256, dtype=dtype), torch.randn(256, 256, dtype=dtype)
    matmul_flops = 2 * a.shape[0] * a.shape[1] * b.shape[1]
    update_rate = matmul_rate = 0.0
    for _ in range(rounds):
        start = time.thread_time()
        planner.update(block)
        update_rate = max(update_rate, block * flops / (time.thread_time() - start))
        start = time.thread_time()
        for _ in range(20 * block):
            torch.mm(a, b)
        matmul_rate = max(matmul_rate, 20 * block * matmul_flops / (time.thread_time() - start))
    return {
        "gflop_per_update": flops / 1e9,
        "update_gflops": update_rate / 1e9,
        "matmul_gflops": matmul_rate / 1e9,
        "fraction": update_rate / matmul_rate,
        "floor_updates_per_s": matmul_rate / flops,
    }


def narrow_orientation(rounds: int = 10, block: int = 20) -> dict[str, float]:
    """Best-block updates/s of the fused fp32 update with ``mlp_passes.mm``'s transposed
    orientation for narrow products (``NARROW`` = 16, the default) and without (0)."""
    from iwvi.planning import mlp_passes

    planner, default = _filled_planner(bf16=False), mlp_passes.NARROW
    best = {"transposed (NARROW=16)": 0.0, "plain (NARROW=0)": 0.0}
    try:
        for _ in range(rounds):
            for name, narrow in zip(best, (default, 0), strict=True):
                mlp_passes.NARROW = narrow
                start = time.thread_time()
                planner.update(block)
                best[name] = max(best[name], block / (time.thread_time() - start))
    finally:
        mlp_passes.NARROW = default
    return best


def profile_fused(bf16: bool, updates: int = 20, rows: int = 12) -> str:
    """A torch.profiler table of the fused update (self CPU time per op)."""
    from torch.profiler import ProfilerActivity, profile

    planner = _filled_planner(1_024, bf16=bf16)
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
    for name, precision in ROOFLINES.items():
        results[name] = roofline(rounds=2 if args.quick else 5, **precision)
    results["narrow_orientation"] = narrow_orientation(rounds=2 if args.quick else 10)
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
    for key, precision in ROOFLINES.items():
        line, dtype = results[key], ("bf16" if precision["bf16"] else "fp32")
        name = dtype + (" compiled" if precision["compile"] else " eager")
        print(
            f"\nroofline, fused {name}: {line['gflop_per_update']:.3f} GFLOP per update at "
            f"{line['update_gflops']:.1f} GFLOP/s; dense {dtype} matmul [512,256]x[256,256] on "
            f"this core: {line['matmul_gflops']:.1f} GFLOP/s; fraction {line['fraction']:.2f}; "
            f"floor {line['floor_updates_per_s']:.0f} updates/s"
        )
    narrow = results["narrow_orientation"]
    plain = narrow["plain (NARROW=0)"]
    print("\nfused fp32 update, narrow products transposed vs plain (updates/s)")
    for name, rate in narrow.items():
        print(f"{name:30s} {rate:10.1f} {rate / plain:7.3f}")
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
    for key, precision in ROOFLINES.items():
        line, dtype = results[key], ("bf16" if precision["bf16"] else "fp32")
        name = dtype + (" compiled" if precision["compile"] else " eager")
        rows.append(
            {
                "figure": f"SAC fused {name} update (GFLOP/s)",
                "ours": line["update_gflops"],
                "baseline": line["matmul_gflops"],
                "baseline_is": f"dense {dtype} matmul [512,256]x[256,256], same core",
                "ratio": line["fraction"],
                "peak_rss_mb": peak_rss_mb(),
            }
        )
    return rows


if __name__ == "__main__":
    main()
