"""Is the penalty û large where the model is wrong? One line per finished run directory.

For each run (the agent it ended with) it rolls the planned policy in each offline task's
real MDP and in the model (``z = μ_m``) and scores the decoder's true one-step NLL and û,
both minus h̃_min, on the offline data, on the policy's real transitions and on the pairs the
policy visits in the model (:func:`iwvi.evaluation.planned_penalty_check`). Writes nothing
unless ``--out`` names a new file: ``{"provenance": ..., "runs": {run directory: summary}}``,
the provenance naming the commit, command and machine it was made with.

    python recipes/penalty_check.py runs/joint/halfcheetah/seed0
    python recipes/penalty_check.py runs/joint/halfcheetah/seed* --out penalty_check.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from iwvi.evaluation import planned_penalty_check
from iwvi.trainers import RunContext, load_run
from iwvi.trainers.provenance import describe_start

COLUMNS = (
    ("offline/nll_mean", "NLL off"),
    ("offline/u_mean", "û off"),
    ("simulated/nll_mean", "NLL sim"),
    ("simulated/nll_median", "med sim"),
    ("simulated/u_mean", "û sim"),
    ("simulated/spearman", "ρ sim"),
    ("simulated/share_above_offline_p99", ">p99"),
    ("simulated/penalty_paid", "paid"),
    ("simulated/penalty_at_true_nll", "at NLL"),
)


def check_run(run_dir: Path, seed: int = 0) -> dict[str, float]:
    """:meth:`~iwvi.evaluation.PenaltyCheck.summary` of the agent ``run_dir`` ended with."""
    config, family, state = load_run(run_dir)
    context = RunContext(config, family)
    shift = float(state.h_min) if config.penalty.shift_by_h_min else 0.0
    check = planned_penalty_check(
        context.learned_bamdp(state),
        state.penalty,
        float(state.kappa),
        float(state.h_min),
        state.data["task_params"][:, 0],
        context.policy(state),
        state.data,
        shift=shift,
        gamma=config.gamma,
        seed=seed,
    )
    return {"kappa": float(state.kappa), "h_min": float(state.h_min), **check.summary()}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="run directories")
    parser.add_argument("--out", type=Path, help="a new JSON file for the summaries")
    parser.add_argument("--seed", type=int, default=0, help="seeds the rollouts")
    args = parser.parse_args(argv)
    if args.out is not None and args.out.exists():
        parser.error(f"--out {args.out} exists; name a new file")
    torch.set_num_threads(1)  # small batched rollouts: one thread is the fast setting here
    provenance = describe_start({"seed": args.seed})
    summaries = {}
    print("run".ljust(48) + "".join(label.rjust(9) for _, label in COLUMNS))
    for run_dir in args.runs:
        summary = summaries[str(run_dir)] = check_run(run_dir, args.seed)
        print(str(run_dir).ljust(48) + "".join(f"{summary[key]:9.2f}" for key, _ in COLUMNS))
    if args.out is not None:
        record = {"provenance": provenance, "runs": summaries}
        args.out.write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
