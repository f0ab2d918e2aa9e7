"""Is the penalty û large where the model is wrong? One line per finished run directory.

For each run (the agent it ended with) it rolls the planned policy in each offline task's
real MDP and in the model (``z = μ_m``) and scores the decoder's true one-step NLL and û,
both minus h̃_min, on the offline data, on the policy's real transitions and on the pairs the
policy visits in the model (:func:`iwvi.evaluation.planned_penalty_check`). Then it scores
other candidate error signals at the same pairs (:mod:`iwvi.evaluation.error_signals`: the
decoder's own spread, the disagreement of ``--ensemble`` decoders refitted on bootstraps of
the offline data, the run's last ŵ), each by its rank correlation with the true NLL and its
AUROC for the pairs above the offline 99th percentile. Writes nothing unless ``--out`` names
a new file: ``{"provenance": ..., "runs": {run directory: summary}}``, the provenance naming
the commit, command and machine it was made with.

    python recipes/penalty_check.py runs/joint/halfcheetah/seed0
    python recipes/penalty_check.py runs/joint/halfcheetah/seed* --out penalty_check.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from iwvi.evaluation import (
    ensemble_nll,
    error_signals,
    fit_decoder_ensemble,
    planned_penalty_check,
    signal_summary,
)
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


SIGNAL_COLUMNS = ("spearman", "auroc", "rise")


def check_run(
    run_dir: Path,
    seed: int = 0,
    ensemble: int = 5,
    ensemble_steps: int = 3000,
    ensemble_lr: float = 1e-3,
) -> dict[str, float]:
    """:meth:`~iwvi.evaluation.PenaltyCheck.summary` of the agent ``run_dir`` ended with, and
    :func:`~iwvi.evaluation.signal_summary` under ``signals/`` (``ensemble`` decoders, each
    fitted for ``ensemble_steps`` minibatches at ``ensemble_lr``; 0 leaves the ensemble out;
    ŵ only where the run fitted one)."""
    config, family, state = load_run(run_dir)
    context = RunContext(config, family)
    check = planned_penalty_check(
        context.learned_bamdp(state),
        context.simulated_reward(state),
        float(state.h_min),
        state.data["task_params"][:, 0],
        context.policy(state),
        state.data,
        gamma=config.gamma,
        seed=seed,
    )
    members, scores = None, {}
    if ensemble > 0:
        members = fit_decoder_ensemble(
            state.model,
            state.data,
            state.task_loc,
            members=ensemble,
            steps=ensemble_steps,
            lr=ensemble_lr,
            seed=seed,
        )
        decoder = float(check.nll["offline"].mean()) + float(state.h_min)
        fit = ensemble_nll(members, state.data, state.task_loc).mean()
        scores["signals/ensemble_disagreement/offline_nll_vs_decoder"] = float(fit) - decoder
    ratio = state.ratio if state.ratio_fits > 0 else None
    signals = error_signals(check, state.model, state.task_loc, state.task_log_var, members, ratio)
    scores.update({f"signals/{k}": v for k, v in signal_summary(signals, check.nll).items()})
    return {"kappa": float(state.kappa), "h_min": float(state.h_min), **check.summary(), **scores}


def signal_lines(summary: dict[str, float]) -> list[str]:
    """One printed line per scored signal of ``summary``: ρ, AUROC and rise (sim pairs)."""
    names = sorted({key.split("/")[1] for key in summary if key.startswith("signals/")} - {"nll"})
    header = "  signal".ljust(26) + "".join(col.rjust(9) for col in SIGNAL_COLUMNS)
    return [header] + [
        f"  {name:<24}"
        + "".join(f"{summary[f'signals/{name}/{col}']:9.2f}" for col in SIGNAL_COLUMNS)
        for name in names
    ]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="run directories")
    parser.add_argument("--out", type=Path, help="a new JSON file for the summaries")
    parser.add_argument("--seed", type=int, default=0, help="seeds the rollouts and the ensemble")
    parser.add_argument(
        "--ensemble", type=int, default=5, help="decoders refitted for the disagreement (0: none)"
    )
    parser.add_argument("--ensemble-steps", type=int, default=3000, help="minibatches per member")
    parser.add_argument("--ensemble-lr", type=float, default=1e-3, help="Adam step of the members")
    args = parser.parse_args(argv)
    if args.out is not None and args.out.exists():
        parser.error(f"--out {args.out} exists; name a new file")
    if args.ensemble < 0:
        parser.error(f"--ensemble {args.ensemble}; expected a count >= 0")
    if args.ensemble_steps < 1 or args.ensemble_lr <= 0:
        parser.error(
            f"--ensemble-steps {args.ensemble_steps}, --ensemble-lr {args.ensemble_lr}; "
            "expected a count >= 1 and a step > 0"
        )
    torch.set_num_threads(1)  # small batched rollouts: one thread is the fast setting here
    ensemble = {"ensemble": args.ensemble, "ensemble_steps": args.ensemble_steps}
    provenance = describe_start({"seed": args.seed, **ensemble, "ensemble_lr": args.ensemble_lr})
    summaries = {}
    print("run".ljust(48) + "".join(label.rjust(9) for _, label in COLUMNS))
    for run_dir in args.runs:
        summary = summaries[str(run_dir)] = check_run(
            run_dir, args.seed, args.ensemble, args.ensemble_steps, args.ensemble_lr
        )
        print(str(run_dir).ljust(48) + "".join(f"{summary[key]:9.2f}" for key, _ in COLUMNS))
        print("\n".join(signal_lines(summary)))
    if args.out is not None:
        record = {"provenance": provenance, "runs": summaries}
        args.out.write_text(json.dumps(record, indent=2) + "\n")


if __name__ == "__main__":
    main()
