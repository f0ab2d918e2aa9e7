"""End-to-end joint run on the pendulum at the full default budget: time per phase.

A full run takes tens of minutes, so by default this reads the ``results.json`` of a
finished run (``python recipes/joint_opt.py``, or the Table 1 sweep); ``--run`` starts one
first. The baseline is the authors' code on this machine (the paper's Sect. V-B): 68 minutes for the
two-stage method alone (pendulum, seed 0), against our whole joint run (two-stage
included).

    python -m benchmarks.bench_joint [--run-dir runs/joint/pendulum/seed0] [--run]

``--against RUN_DIR`` compares the phase groups of two finished runs made on the same CPU
(e.g. ``--run-dir runs/joint/halfcheetah/seed0 --against runs/joint/pendulum/seed2``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from benchmarks.common import print_table

REPO = Path(__file__).resolve().parents[1]
AUTHORS_TWO_STAGE_SECONDS = 68 * 60
"""The authors' code, two-stage on pendulum seed 0, on this machine (the paper's Sect. V-B)."""
GROUPS = {
    "VAE fits": lambda name: name.endswith("/vae"),
    "ratio fits": lambda name: name.endswith("/ratio"),
    "penalty fits": lambda name: name.endswith("/penalty"),
    "planning": lambda name: name.endswith("/planning"),
    "evaluation": lambda name: name.endswith("/evaluation") or name == "bounds",
}


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--run-dir", type=Path, default=REPO / "runs" / "joint" / "pendulum" / "seed0"
    )
    parser.add_argument("--run", action="store_true", help="run the job first (tens of minutes)")
    parser.add_argument("--against", type=Path, help="another finished run to compare with")
    args = parser.parse_args(argv)
    results_path = args.run_dir / "results.json"
    if args.run:
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        cmd = [sys.executable, str(REPO / "recipes" / "joint_opt.py"), f"run_dir={args.run_dir}"]
        subprocess.run(cmd, env=env, check=True)
    if not results_path.exists():
        print(f"no finished run at {args.run_dir} (pass --run to start one); skipped")
        return []
    phases = json.loads(results_path.read_text())["phases"]
    other = None
    if args.against is not None:
        other = json.loads((args.against / "results.json").read_text())["phases"]
    rows = []
    for group, member in GROUPS.items():
        names = [name for name in phases if member(name)]
        row = {
            "figure": f"joint run: {group} ({len(names)} phases, s)",
            "ours": sum(phases[name]["seconds"] for name in names),
            "peak_rss_mb": max((phases[n].get("peak_rss_mb", 0.0) for n in names), default=None)
            or None,
        }
        if other is not None:
            base = sum(v["seconds"] for n, v in other.items() if member(n))
            row.update(baseline=base, baseline_is=str(args.against), ratio=base / row["ours"])
        rows.append(row)
    total = sum(p["seconds"] for p in phases.values())
    rows.append(
        {
            "figure": "joint run, total (s)",
            "ours": total,
            "baseline": float(AUTHORS_TWO_STAGE_SECONDS),
            "baseline_is": "authors' code, two-stage only (the paper's Sect. V-B)",
            "ratio": AUTHORS_TWO_STAGE_SECONDS / total,
            "peak_rss_mb": max((p.get("peak_rss_mb", 0.0) for p in phases.values()), default=None)
            or None,
        }
    )
    print_table(rows, ["figure", "ours", "baseline", "ratio", "baseline_is", "peak_rss_mb"])
    return rows


if __name__ == "__main__":
    main()
