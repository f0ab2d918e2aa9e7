"""Fitting speed: the VAE, density-ratio and penalty fits, batched vs one task per step.

Each fit is the shared :class:`~iwvi.trainers.EarlyStoppedFitter` on the default pendulum
dataset (100 tasks × 200 transitions, 80 for training), timed for a fixed number of epochs
(early stopping off). Ours: ``tasks_per_step=4`` (the default); baseline: one task per step,
as the authors' code fits. Both runs of a fit start from the same weights and do the same
number of epochs after one untimed warm-up epoch, so the ratio is epochs/s.

    python -m benchmarks.bench_fit [--epochs 20]
"""

from __future__ import annotations

import argparse
import copy
import time

import torch
from tensordict import TensorDict

from benchmarks.common import comparison_row, print_table, setup
from iwvi.data import collect_offline_dataset, split_tasks
from iwvi.models import BAMDPModel
from iwvi.models.conditioned import DensityRatioModel, PenaltyModel
from iwvi.objectives import ELBOLoss
from iwvi.objectives.penalty import PenaltyLoss
from iwvi.objectives.ratio import DensityRatioLoss
from iwvi.tasks import ViscousPendulum
from iwvi.trainers import EarlyStoppedFitter, FitConfig


def _fits(data, simulated):
    """``{name: (module, loss_fn, data)}`` for the three fits of a run."""
    family = ViscousPendulum()
    s_dim, a_dim = family.state_dim, family.action_dim
    model = BAMDPModel(s_dim, a_dim)
    model.fit_normalization(data)
    with torch.no_grad():
        loc, log_var = model.encode(data)
    per_step = data.clone(False)
    per_step["task_loc"] = loc.unsqueeze(1).expand(*data.batch_size, -1)
    per_step["task_log_var"] = log_var.unsqueeze(1).expand(*data.batch_size, -1)
    penalty = PenaltyModel(s_dim, a_dim, 1)
    ratio = DensityRatioModel(s_dim, a_dim, 1)

    def ratio_part(td):
        return TensorDict(
            observation=td["observation"],
            action=td["action"],
            z=per_step["task_loc"],
            task_loc=per_step["task_loc"],
            batch_size=td.batch_size,
        )

    pairs = TensorDict(
        offline=ratio_part(data), simulated=ratio_part(simulated), batch_size=data.batch_size[:1]
    )
    frozen = copy.deepcopy(model).requires_grad_(False)
    return {
        "vae": (model, ELBOLoss(model), data),
        "ratio": (ratio, DensityRatioLoss(ratio), pairs),
        "penalty": (penalty, PenaltyLoss(penalty, frozen), per_step),
    }


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=20)
    args = parser.parse_args(argv)
    setup()
    family = ViscousPendulum()
    data = collect_offline_dataset(family, num_tasks=100, num_transitions=200, seed=0)
    simulated = collect_offline_dataset(family, num_tasks=100, num_transitions=200, seed=1)
    rows = []
    for name, (module, loss_fn, fit_data) in _fits(data, simulated).items():
        ours = _rate(module, loss_fn, fit_data, 4, args.epochs)
        base = _rate(module, loss_fn, fit_data, 1, args.epochs)
        rows.append(
            comparison_row(
                f"{name} fit, 80 tasks × 200 (epochs/s)", ours, base, "one task per step"
            )
        )
    print_table(rows, ["figure", "ours", "baseline", "ratio", "baseline_is"])
    return rows


def _rate(module, loss_fn, data, tasks_per_step: int, epochs: int) -> float:
    """Epochs/s of a fit on a fresh deep copy of the module and its loss (same start)."""
    module_copy, loss_copy = copy.deepcopy((module, loss_fn))
    train, valid = split_tasks(data, 20)
    config = FitConfig(patience=10 * epochs, max_epochs=epochs, tasks_per_step=tasks_per_step)
    warmup = FitConfig(max_epochs=1, tasks_per_step=tasks_per_step)
    EarlyStoppedFitter(module_copy, loss_copy, warmup, progress=False).fit(train, valid)
    fitter = EarlyStoppedFitter(module_copy, loss_copy, config, progress=False)
    start = time.perf_counter()
    fitter.fit(train, valid)
    return epochs / (time.perf_counter() - start)


if __name__ == "__main__":
    main()
