"""Speed of the online belief updaters: transitions per second, one thread, no autograd.

Every updater steps ``B`` envs of a real episode (uniform-random policy) with a decoder fitted
as in ``belief_accuracy.py``: pendulum (z_dim 1, H 48, grid 64) and cartpole (z_dim 2, H 64,
grid 16² = 256). The brute force (reference settings: 27 starts, Adam lr 2e-3, ≤ 5000
iterations, patience 5) runs at B = 1 after 20, 100 and 200 transitions; its mean time per
transition is the baseline of the ratios. Times are the best of several repeats, so other
work on the machine inflates them less.

    python -m benchmarks.bench_belief [--batch-sizes 1,256,1024,4096] [--budget 2.0]
"""

from __future__ import annotations

import argparse
import time

import torch

from benchmarks.belief_reference import BruteForceBelief
from benchmarks.belief_setup import brute_force_at, fit_latent_decoder, random_policy, rollout
from iwvi.models.belief import (
    BeliefUpdater,
    GaussianFilterBelief,
    GridBelief,
    VariationalBelief,
)
from iwvi.tasks import CartpoleSwingUp, ViscousPendulum


def transitions_per_second(updater: BeliefUpdater, states, actions, budget: float) -> float:
    """Best time of one update of all envs (after 2 warm-up steps), as transitions/s."""
    belief = updater.init_state(states.shape[0])
    for t in range(2):
        belief = updater.update(belief, states[:, t], actions[:, t], states[:, t + 1])
    best, spent, t = float("inf"), 0.0, 2
    while spent < budget or best == float("inf"):
        start = time.perf_counter()
        belief = updater.update(belief, states[:, t], actions[:, t], states[:, t + 1])
        elapsed = time.perf_counter() - start
        best, spent, t = min(best, elapsed), spent + elapsed, t + 1
        if t == actions.shape[1]:
            t = 2
    return states.shape[0] / best


def brute_force_seconds(net, states, actions, checkpoints=(20, 100, 200)) -> float:
    """Mean seconds of one brute-force step at B = 1 after ``checkpoints`` transitions."""
    bf = BruteForceBelief(net, horizon=actions.shape[1], num_nodes=5 if net.z_dim == 1 else 3)
    start = time.perf_counter()
    brute_force_at(bf, states[:1], actions[:1], list(checkpoints))
    return (time.perf_counter() - start) / len(checkpoints)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--batch-sizes", type=lambda s: [int(x) for x in s.split(",")], default=[1, 256, 1024, 4096]
    )
    parser.add_argument("--budget", type=float, default=2.0, help="seconds per measurement")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    results = []
    for family in (ViscousPendulum(), CartpoleSwingUp()):
        net, _ = fit_latent_decoder(family)
        gen = torch.Generator().manual_seed(1)
        params = family.sample_params((max(args.batch_sizes),), gen)
        states, actions = rollout(family, params, random_policy(family), 200, seed=2)
        with torch.no_grad():
            bf_s = brute_force_seconds(net, states, actions)
        updaters = {
            "grid (reverse-KL, default)": GridBelief(net),
            "grid (moments)": GridBelief(net, fit="moments"),
            "variational (2 steps)": VariationalBelief(net),
            "gaussian filter": GaussianFilterBelief(net),
        }
        for name, updater in updaters.items():
            row = {"z_dim": net.z_dim, "method": name, "grid": getattr(updater, "num_points", "")}
            for b in args.batch_sizes:
                row[b] = transitions_per_second(updater, states[:b], actions[:b], args.budget)
            row["x_bf"] = {b: row[b] * bf_s for b in args.batch_sizes}
            results.append(row)
        results.append(
            {
                "z_dim": net.z_dim,
                "method": "brute force (B=1)",
                "grid": "",
                1: 1.0 / bf_s,
                "x_bf": {1: 1.0},
                "seconds": bf_s,
            }
        )
    print_table(results, args.batch_sizes)
    return {"rows": results}


def table_rows(result: dict) -> list[dict]:
    """Rows of the suite table: each updater at each batch size vs brute force at B = 1."""
    from benchmarks.common import peak_rss_mb

    rows = []
    brute = {r["z_dim"]: r[1] for r in result["rows"] if r["method"].startswith("brute")}
    for r in result["rows"]:
        if r["method"].startswith("brute"):
            continue
        for b in (k for k in r if isinstance(k, int)):
            rows.append(
                {
                    "figure": f"belief {r['method']}, z_dim {r['z_dim']}, B={b} (transitions/s)",
                    "ours": r[b],
                    "baseline": brute[r["z_dim"]],
                    "baseline_is": "brute-force optimisation per step, B=1",
                    "ratio": r[b] / brute[r["z_dim"]],
                    "peak_rss_mb": peak_rss_mb(),
                }
            )
    return rows


def print_table(rows: list[dict], batch_sizes: list[int]) -> None:
    cols = "".join(f"{f'B={b}':>11}" for b in batch_sizes)
    ratios = "".join(f"{f'×bf B={b}':>13}" for b in batch_sizes)
    header = f"{'z':>2} {'method':<27} {'G':>4}{cols}{ratios}"
    print("transitions per second (one thread); ×bf = per-transition speed-up over brute force")
    print(header)
    print("-" * len(header))
    for r in rows:
        rates = "".join(_rate(r[b]) if b in r else f"{'':>11}" for b in batch_sizes)
        x = "".join(
            f"{r['x_bf'][b]:>13,.0f}" if b in r["x_bf"] else f"{'':>13}" for b in batch_sizes
        )
        note = f"   ({r['seconds']:.2f} s per step)" if "seconds" in r else ""
        print(f"{r['z_dim']:>2} {r['method']:<27} {r['grid']!s:>4}{rates}{x}{note}")


def _rate(value: float) -> str:
    return f"{value:>11,.0f}" if value >= 10 else f"{value:>11.3f}"


if __name__ == "__main__":
    main()
