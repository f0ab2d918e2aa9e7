"""Why the plain VAE fit varies between seeds: per-task validation error against coverage.

For each seed, collects the offline dataset exactly as ``recipes/joint_opt.py`` does, runs the
trainer's ``it1/vae`` phase at the committed defaults, and reports the validation −ELBO, its
best epoch, the per-task validation NLL at z = μ_m and how far each validation task's states
lie outside the training tasks' range (the angle is never wrapped, so a random policy can spin
a validation pendulum to angles no training task reached).

    python -m studies.vae_seeds --task pendulum --seeds 0,1,2,3,4 [--raw-angles] [--out f.json]

``--raw-angles`` runs the same fits with ``model.angle_features=false``: the networks of
eqs. 3 and 11, which see the unwrapped angle itself instead of its (sin, cos).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from iwvi.config.hydra import to_run_config
from iwvi.data import collect_offline_dataset
from iwvi.tasks import make_family
from iwvi.trainers import RunContext, make_run_state, phase_seed
from iwvi.trainers.phases import FitModel
from studies.vae_fit import per_task_nll

RECIPES = Path(__file__).resolve().parents[1] / "recipes"


def outside_fraction(train_state: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
    """Per task of ``state [M, N, S]``: fraction of transitions with a coordinate outside the
    range ``[min, max]`` the training states span."""
    low = train_state.flatten(0, -2).min(0).values
    high = train_state.flatten(0, -2).max(0).values
    out = (state < low) | (state > high)
    return out.any(-1).float().mean(-1)


def diagnose(task: str, seed: int, angle_features: bool = True) -> dict:
    """The recipe's config (``recipes/config/joint_opt.yaml`` with ``task`` and ``seed``)."""
    overrides = [f"task={task}", f"seed={seed}", f"model.angle_features={angle_features}"]
    with initialize_config_dir(config_dir=str(RECIPES / "config"), version_base="1.3"):
        config = to_run_config(compose("joint_opt", overrides=[*overrides, "progress=false"]))
    family = make_family(task, variant=config.variant)
    data = collect_offline_dataset(
        family,
        num_tasks=config.data.num_tasks,
        num_transitions=config.data.num_transitions,
        seed=seed,
    )
    run = make_run_state(config, family, data)
    index = 1 if config.bounds.random or config.bounds.oracle else 0  # it1/vae, as in the run
    torch.manual_seed(phase_seed(config.seed, index))
    FitModel("it1/vae", 1).run(run, RunContext(config, family))
    fit = run.results["phases"]["it1/vae"]
    model, nv = run.model, config.data.num_validation
    nll = per_task_nll(model, run.data, run.task_loc)
    state = run.data["observation"]
    outside = outside_fraction(state[nv:], state[:nv])
    valid_nll, train_nll = nll[:nv], nll[nv:]
    worst = valid_nll.argsort(descending=True)[:3]
    return {
        "seed": seed,
        "angle_features": angle_features,
        "best_epoch": fit.get("best_epoch"),
        "epochs": fit.get("epochs"),
        "valid_neg_elbo": fit.get("best_valid_loss"),
        "train_nll_median": round(float(train_nll.median()), 3),
        "valid_nll_median": round(float(valid_nll.median()), 3),
        "valid_nll_max": round(float(valid_nll.max()), 3),
        "valid_tasks_outside_train_range": int((outside > 0).sum()),
        "worst_valid_tasks": [
            {
                "task": int(t),
                "nll": round(float(valid_nll[t]), 3),
                "outside_fraction": round(float(outside[t]), 3),
                "max_abs_state": [round(float(v), 1) for v in state[t].abs().amax(0)],
            }
            for t in worst
        ],
        "train_max_abs_state": [round(float(v), 1) for v in state[nv:].abs().flatten(0, 1).amax(0)],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="pendulum")
    parser.add_argument("--seeds", default="0,1,2,3,4")
    parser.add_argument("--raw-angles", action="store_true")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = []
    for seed in (int(s) for s in args.seeds.split(",")):
        row = diagnose(args.task, seed, angle_features=not args.raw_angles)
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
