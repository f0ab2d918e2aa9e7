"""Runs every side-by-side benchmark; prints one table and writes it to benchmarks/results.json.

Each suite runs in its own process (one torch thread), so its peak memory (RSS) is its own.
Every row has: figure, ours, baseline (what it is), ratio, peak_rss_mb.

    python -m benchmarks                      # all of them (~15 minutes on this machine)
    python -m benchmarks sim_env sac          # some of them
    python -m benchmarks --quick              # smaller measurements, for a smoke check
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks.common import print_table, write_json

SUITES = {
    "sim_env": ("benchmarks.bench_sim_env", [], ["--batches", "1,256", "--brute-force-steps", "3"]),
    "sac": ("benchmarks.bench_sac", [], ["--quick"]),
    "collector": ("benchmarks.bench_collector", [], ["--rounds", "2", "--steps", "10"]),
    "objective": ("benchmarks.bench_objective", [], ["--transitions", "192", "--episodes", "32"]),
    "phase_checkpoint": (
        "benchmarks.bench_phase_checkpoint",
        [],
        ["--transitions", "256", "--every", "128"],
    ),
    "fit": ("benchmarks.bench_fit", [], ["--epochs", "2"]),
    "eval": ("benchmarks.bench_eval", [], ["--loop-tasks", "2"]),
    "real_env": ("benchmarks.bench_real_env", [], []),
    "planning": ("benchmarks.bench_planning", ["--transitions", "2000"], ["--transitions", "200"]),
    "mujoco": ("benchmarks.bench_mujoco", [], ["--batch", "16"]),
    "belief": ("benchmarks.bench_belief", [], None),
    "joint": ("benchmarks.bench_joint", [], []),
    "ensemble": (
        "benchmarks.bench_ensemble",
        [],
        ["--transitions", "64", "--blocks", "1", "--timed-epochs", "1", "--timed-steps", "5"],
    ),
    "peers": (
        "benchmarks.bench_peers",
        [],
        ["--steps", "3", "--blocks", "1", "--algos", "td3bc,bc"],
    ),
}
"""name: (module, arguments, arguments with --quick; None: skipped with --quick)"""
DEVICE_SUITES = ("planning",)
"""The suites that take ``--device``."""
COLUMNS = ["suite", "figure", "ours", "baseline", "ratio", "baseline_is", "peak_rss_mb"]


def run_suite(name: str, quick: bool, extra: list[str] | None = None) -> list[dict]:
    """Runs one suite in a fresh process (its arguments, then ``extra``) and returns its
    table rows."""
    module, args, quick_args = SUITES[name]
    args = [*(quick_args if quick else args), *(extra or [])]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "rows.json"
        code = (
            "import json, sys, importlib; from benchmarks.common import setup, table_rows; "
            f"setup(); m = importlib.import_module({module!r}); "
            f"rows = table_rows(m, m.main({args!r})); "
            f"open({str(out)!r}, 'w').write(json.dumps(rows))"
        )
        env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
        subprocess.run([sys.executable, "-c", code], check=True, env=env)
        rows = json.loads(out.read_text())
    return [{"suite": name, **row} for row in rows]


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("suites", nargs="*", help=f"some of {sorted(SUITES)}")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("results.json"))
    parser.add_argument(
        "--device", help="the device of the suites that take one (planning), e.g. cuda"
    )
    args = parser.parse_args(argv)
    unknown = sorted(set(args.suites) - set(SUITES))
    if unknown:
        raise SystemExit(f"unknown benchmark(s) {unknown}; expected some of {sorted(SUITES)}")
    rows = []
    for name in args.suites or list(SUITES):
        if args.quick and SUITES[name][2] is None:
            print(f"\n== {name}: skipped with --quick ==", flush=True)
            continue
        print(f"\n== {name} ==", flush=True)
        takes_device = name in DEVICE_SUITES and args.device is not None
        rows += run_suite(name, args.quick, ["--device", args.device] if takes_device else None)
    print("\n== all benchmarks (one torch thread per process) ==")
    print_table(rows, COLUMNS)
    write_json(rows, args.out)
    print(f"written: {args.out}")
    return rows


if __name__ == "__main__":
    main()
