"""Scaling study: cost and peak memory of the pieces that grow with the work.

Pieces (pendulum sizes: state 2, action 1, default widths, one torch thread):

- ``elbo``: one ELBO gradient step (encoder + decoder + Adam) over ``M × N`` transitions in
  one batch (``tasks_per_step=None``);
- ``ratio``: one density-ratio gradient step over ``M × N`` offline + ``M × N`` simulated pairs;
- ``belief``: one belief update of ``B`` envs (grid, filter, variational updaters);
- ``sim_env``: one step of the simulation BAMDP env (decoder, grid belief, reward) of ``B`` envs.

Axes: tasks ``M`` (10 … 10,000), transitions per task ``N`` (50 … 2,000), batch ``B``
(1 … 4,096), ``z_dim`` (1 … 8). Each (piece, axis) runs in a fresh process over increasing
sizes, so the process's peak RSS after a point is that point's peak; the table reports it
minus the RSS before the first point (``mem_mb``; the smallest size is run once before that baseline, so imports and lazy
initialisation are not counted). Times are the best of repeats within a
short budget per point. ``fit`` gives the log-log slope of time per call against the axis
over all points and over the upper half (the asymptotic growth: 1 = linear).

    python -m studies.scaling                 # everything (~5-10 minutes on 2 busy cores)
    python -m studies.scaling --quick --out /tmp/scaling.json  # small sizes, a smoke check
    python -m studies.scaling --only elbo:M belief:B
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from iwvi.trainers.provenance import git_state

ROOT = Path(__file__).resolve().parents[1]
S_DIM, A_DIM = 2, 1

# (piece, axis, variant): values, fixed sizes
AXES: dict[tuple[str, str, str], tuple[list[int], dict[str, int]]] = {
    ("elbo", "M", ""): ([10, 30, 100, 300, 1000, 3000, 10000], {"N": 50, "z": 1}),
    ("elbo", "N", ""): ([50, 100, 200, 500, 1000, 2000], {"M": 100, "z": 1}),
    ("elbo", "z_dim", ""): ([1, 2, 4, 8], {"M": 100, "N": 200}),
    ("ratio", "M", ""): ([10, 30, 100, 300, 1000, 3000, 10000], {"N": 50, "z": 1}),
    ("ratio", "N", ""): ([50, 100, 200, 500, 1000, 2000], {"M": 100, "z": 1}),
    ("belief", "B", "grid"): ([1, 4, 16, 64, 256, 1024, 4096], {"z": 1}),
    ("belief", "B", "filter"): ([1, 4, 16, 64, 256, 1024, 4096], {"z": 1}),
    ("belief", "B", "variational"): ([1, 4, 16, 64, 256, 1024], {"z": 1}),
    ("belief", "z_dim", "grid"): ([1, 2, 3], {"B": 256}),
    ("belief", "z_dim", "filter"): ([1, 2, 3, 4, 6, 8], {"B": 256}),
    ("belief", "z_dim", "variational"): ([1, 2, 3, 4], {"B": 16}),
    ("sim_env", "B", "grid"): ([1, 4, 16, 64, 256, 1024, 4096], {"M": 100, "z": 1}),
    ("sim_env", "M", "grid"): ([10, 100, 1000, 10000], {"B": 256, "z": 1}),
    ("sim_env", "z_dim", "grid"): ([1, 2, 3], {"B": 256, "M": 100}),
}
QUICK = {"M": 300, "N": 200, "B": 256, "z_dim": 3}
"""--quick: the largest value kept per axis"""


def best_time(fn: Callable[[], object], budget: float, max_calls: int = 50) -> float:
    """Best seconds of one call of ``fn`` (one warm-up call, then repeats within ``budget``)."""
    fn()
    best, spent, calls = math.inf, 0.0, 0
    while calls < 2 or (spent < budget and calls < max_calls):
        start = time.perf_counter()
        fn()
        elapsed = time.perf_counter() - start
        best, spent, calls = min(best, elapsed), spent + elapsed, calls + 1
    return best


def offline_batch(m: int, n: int) -> TensorDict:
    obs = torch.randn(m, n, S_DIM)
    return TensorDict(
        observation=obs,
        action=torch.rand(m, n, A_DIM) * 4 - 2,
        next=TensorDict(observation=obs + 0.1 * torch.randn(m, n, S_DIM)),
        batch_size=[m, n],
    )


def elbo_step(sizes: dict[str, int]) -> tuple[Callable[[], object], int]:
    from iwvi.models import BAMDPModel, ModelConfig
    from iwvi.objectives import ELBOLoss

    model = BAMDPModel(S_DIM, A_DIM, ModelConfig(z_dim=sizes["z"]))
    loss_fn, data = ELBOLoss(model), offline_batch(sizes["M"], sizes["N"])
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)

    def step():
        loss = loss_fn(data)["loss_elbo"]
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    return step, sizes["M"] * sizes["N"]


def ratio_step(sizes: dict[str, int]) -> tuple[Callable[[], object], int]:
    from iwvi.models.conditioned import DensityRatioModel
    from iwvi.objectives.ratio import DensityRatioLoss

    m, n, z_dim = sizes["M"], sizes["N"], sizes["z"]
    ratio = DensityRatioModel(S_DIM, A_DIM, z_dim)
    loss_fn = DensityRatioLoss(ratio)

    def part():
        z = torch.randn(m, 1, z_dim).expand(m, n, z_dim)
        return TensorDict(
            observation=torch.randn(m, n, S_DIM),
            action=torch.randn(m, n, A_DIM),
            z=z,
            task_loc=z,
            batch_size=[m, n],
        )

    pairs = TensorDict(offline=part(), simulated=part(), batch_size=[m])
    optimizer = torch.optim.Adam(ratio.parameters(), lr=1e-4)

    def step():
        loss = loss_fn(pairs)["loss_ratio"]
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    return step, 2 * m * n


def make_updater(kind: str, z_dim: int, net=None):
    from iwvi.config import BeliefConfig
    from iwvi.models import GaussianDynamicsNet
    from iwvi.trainers.builders import make_belief

    net = net or GaussianDynamicsNet(S_DIM, A_DIM, z_dim)
    prior = (torch.zeros(z_dim), torch.zeros(z_dim))
    return make_belief(BeliefConfig(kind=kind), net, *prior, horizon=200)


def belief_update(sizes: dict[str, int], kind: str) -> tuple[Callable[[], object], int]:
    b = sizes["B"]
    updater = make_updater(kind, sizes["z"])
    belief = updater.init_state(b)
    s, a = torch.randn(b, S_DIM), torch.randn(b, A_DIM)
    for _ in range(5):  # a few transitions in (history-based updaters fill their buffer)
        belief = updater.update(belief, s, a, s + 0.1 * torch.randn_like(s))
    s2 = s + 0.1 * torch.randn_like(s)
    return (lambda: updater.update(belief, s, a, s2)), b


def sim_env_step(sizes: dict[str, int], kind: str) -> tuple[Callable[[], object], int]:
    from torchrl.envs.utils import RandomPolicy

    from iwvi.envs import LearnedBAMDP, SimulationBAMDPEnv
    from iwvi.models import BAMDPModel, ModelConfig
    from iwvi.tasks import ViscousPendulum

    b, m, z_dim = sizes["B"], sizes["M"], sizes["z"]
    model = BAMDPModel(S_DIM, A_DIM, ModelConfig(z_dim=z_dim))
    updater = make_updater(kind, z_dim, model.decoder)
    bamdp = LearnedBAMDP(
        ViscousPendulum(),
        model,
        torch.randn(m, z_dim),
        torch.full((m, z_dim), -6.0),
        updater,
        torch.tensor([300.0, 40.0]),
    )
    env = SimulationBAMDPEnv(bamdp, batch_size=[b])
    policy = RandomPolicy(env.action_spec)
    td = env.reset()

    def step():
        nonlocal td
        td = env.step_and_maybe_reset(policy(td))[1]

    return step, b


PIECES = {"elbo": elbo_step, "ratio": ratio_step, "belief": belief_update, "sim_env": sim_env_step}
UNITS = {"elbo": "transition", "ratio": "pair", "belief": "env", "sim_env": "env"}


def worker(piece: str, axis: str, variant: str, values: list[int], budget: float) -> list[dict]:
    """Measures one axis in this process, smallest size first."""
    torch.set_num_threads(1)
    torch.manual_seed(0)
    _, fixed = AXES[piece, axis, variant]
    key = {"z_dim": "z"}.get(axis, axis)
    make = PIECES[piece]

    def build(value: int) -> tuple[Callable[[], object], int]:
        sizes = {**fixed, key: value}
        return make(sizes, variant) if variant else make(sizes)

    build(values[0])[0]()  # imports and lazy initialisation before the memory baseline
    base_rss = _rss_mb()
    rows = []
    for value in values:
        sizes = {**fixed, key: value}
        fn, units = build(value)
        seconds = best_time(fn, budget)
        rows.append(
            {
                "piece": piece,
                "variant": variant,
                "axis": axis,
                "value": value,
                "sizes": sizes,
                "seconds": seconds,
                "us_per_unit": 1e6 * seconds / units,
                "unit": UNITS[piece],
                "mem_mb": _rss_mb() - base_rss,
            }
        )
        print(json.dumps(rows[-1]), flush=True)
        del fn
    return rows


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def slope(xs, ys) -> float:
    """Least-squares slope of ``log y`` against ``log x``."""
    if len(xs) < 2:
        return float("nan")
    return float(np.polyfit(np.log(xs), np.log(ys), 1)[0])


def fits(rows: list[dict]) -> list[dict]:
    """Per (piece, variant, axis): slopes of time and of memory, all points / upper half."""
    out = []
    for key in dict.fromkeys((r["piece"], r["variant"], r["axis"]) for r in rows):
        pts = [r for r in rows if (r["piece"], r["variant"], r["axis"]) == key]
        xs, ts = [r["value"] for r in pts], [r["seconds"] for r in pts]
        upper = pts[len(pts) // 2 :] if len(pts) >= 4 else pts
        mem = [(r["value"], r["mem_mb"]) for r in upper if r["mem_mb"] > 1.0]
        out.append(
            {
                "piece": key[0],
                "variant": key[1],
                "axis": key[2],
                "range": f"{xs[0]}–{xs[-1]}",
                "time_slope": slope(xs, ts),
                "time_slope_upper": slope(
                    [r["value"] for r in upper], [r["seconds"] for r in upper]
                ),
                "mem_slope_upper": slope(*zip(*mem, strict=True)) if len(mem) >= 2 else None,
                "largest_s": ts[-1],
                "largest_mem_mb": pts[-1]["mem_mb"],
            }
        )
    return out


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes_names = ["M", "N", "B", "z_dim"]
    fig, axs = plt.subplots(2, 4, figsize=(16, 7))
    for col, axis in enumerate(axes_names):
        for key in dict.fromkeys((r["piece"], r["variant"]) for r in rows if r["axis"] == axis):
            pts = [r for r in rows if (r["piece"], r["variant"]) == key and r["axis"] == axis]
            label = "/".join(k for k in key if k)
            xs = [r["value"] for r in pts]
            ms = [1e3 * r["seconds"] for r in pts]
            if axis == "z_dim":  # exponential growth: a straight line on log-linear axes
                axs[0, col].semilogy(xs, ms, "o-", label=label)
                axs[1, col].plot(xs, [r["mem_mb"] for r in pts], "o-", label=label)
            else:
                axs[0, col].loglog(xs, ms, "o-", label=label)
                axs[1, col].semilogx(xs, [r["mem_mb"] for r in pts], "o-", label=label)
        axs[0, col].set_title(f"time per call vs {axis}")
        axs[0, col].set_ylabel("ms per call")
        axs[1, col].set_ylabel("peak RSS increase (MB)")
        axs[1, col].set_xlabel(axis)
        axs[0, col].legend(fontsize=7)
        axs[0, col].grid(True, which="both", alpha=0.3)
        axs[1, col].grid(True, which="both", alpha=0.3)
    fig.suptitle("iwvi scaling (one torch thread, 2 contended cores)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--only", nargs="*", default=None, help="piece:axis[:variant] ...")
    parser.add_argument("--budget", type=float, default=0.3, help="seconds of repeats per point")
    parser.add_argument(
        "--out", type=Path, default=ROOT / "results" / "scaling" / "pendulum" / "scaling.json"
    )
    parser.add_argument("--plot", type=Path, default=ROOT / "docs" / "figures" / "scaling.png")
    parser.add_argument("--worker", nargs=4, metavar=("PIECE", "AXIS", "VARIANT", "VALUES"))
    args = parser.parse_args(argv)
    if args.worker:
        piece, axis, variant, values = args.worker
        worker(piece, axis, variant, [int(v) for v in values.split(",")], args.budget)
        return {}
    from benchmarks.common import print_table

    rows: list[dict] = []
    for (piece, axis, variant), (values, _) in AXES.items():
        name = ":".join(k for k in (piece, axis, variant) if k)
        if args.only and not any(name.startswith(o) for o in args.only):
            continue
        if args.quick:
            values = [v for v in values if v <= QUICK[axis]]
        print(f"-- {name}: {values}", flush=True)
        start = time.perf_counter()
        cmd = [sys.executable, "-m", "studies.scaling", "--budget", str(args.budget)]
        cmd += ["--worker", piece, axis, variant or "", ",".join(map(str, values))]
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        out = subprocess.run(cmd, check=True, env=env, cwd=ROOT, capture_output=True, text=True)
        rows += [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
        print(f"   {time.perf_counter() - start:.1f} s", flush=True)
    table = [
        {**{k: r[k] for k in ("piece", "variant", "axis", "value")}, "ms": 1e3 * r["seconds"]}
        | {f"µs/{r['unit']}": r["us_per_unit"], "mem_mb": r["mem_mb"]}
        for r in rows
    ]
    columns = ["piece", "variant", "axis", "value", "ms", "µs/transition", "µs/pair", "µs/env"]
    print_table(table, [*columns, "mem_mb"])
    growth = fits(rows)
    print()
    print_table(growth, list(growth[0]))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    commit, dirty = git_state()
    result = {"points": rows, "fits": growth, "provenance": {"commit": commit, "dirty": dirty}}
    args.out.write_text(json.dumps(result, indent=2))
    plot(rows, args.plot)
    print(f"written: {args.out}, {args.plot}")
    return result


if __name__ == "__main__":
    main()
