"""VAE fitting on the default pendulum dataset: time to early stop, Spearman(μ_m, c), NLL.

Compares, in one run, encoder variants (aggregation, input normalisation) and batching all
training tasks in one step against one task per step (the authors' way), plus a decoder
without a latent as the floor the latent must beat.

    python studies/vae_fit.py [--runs sum-encnorm:8,sum-encnorm:1]
"""

from __future__ import annotations

import argparse
import json
import time

import torch
from tensordict import TensorDict

from iwvi.data import collect_offline_dataset, split_tasks
from iwvi.evaluation import spearman
from iwvi.models import BAMDPModel, ModelConfig
from iwvi.tasks import make_family
from iwvi.trainers import EarlyStoppedFitter, FitConfig, fit_vae

VARIANTS = {
    "sum": ModelConfig(aggregation="sum", normalize_encoder_inputs=False),
    "sum-encnorm": ModelConfig(aggregation="sum", normalize_encoder_inputs=True),
    "mean-encnorm": ModelConfig(aggregation="mean", normalize_encoder_inputs=True),
    "sum-norm": ModelConfig(
        aggregation="sum", normalize_encoder_inputs=True, normalize_decoder_inputs=True
    ),
}
"""Encoder variants; ``sum-encnorm`` is the default ModelConfig."""

DEFAULT_RUNS = "sum:4,sum-encnorm:80,sum-encnorm:4,sum-encnorm:1"
"""``variant:tasks_per_step`` pairs run by default (``sum-encnorm:1`` is the authors' way)."""


@torch.no_grad()
def per_task_nll(model: BAMDPModel, data, z: torch.Tensor) -> torch.Tensor:
    """Mean per-transition −log P̂(Δs | s, a, z_m) of every task, with a given z per task: ``[M]``."""
    state, action, delta = model.transitions(data)
    z = z.unsqueeze(-2).expand(*state.shape[:-1], -1)
    return -model.decoder.log_prob(state, action, z, delta).mean(-1)


def run_variant(name, cfg, train, valid, data, tasks_per_step, seed):
    torch.manual_seed(seed)
    model = BAMDPModel(2, 1, cfg)
    start = time.perf_counter()
    result = fit_vae(model, train, valid, FitConfig(tasks_per_step=tasks_per_step), progress=False)
    seconds = time.perf_counter() - start
    with torch.no_grad():
        loc, log_var = model.encode(data)
        valid_loc, _ = model.encode(valid)
    viscosity = data["task_params"][:, 0, 0]
    return {
        "variant": name,
        "tasks_per_step": tasks_per_step or train.batch_size[0],
        "seconds": round(seconds, 1),
        "epochs": result.epochs,
        "best_epoch": result.best_epoch,
        "valid_neg_elbo": round(result.best_valid_loss, 2),
        "valid_nll_at_mu": round(float(per_task_nll(model, valid, valid_loc).mean()), 4),
        "spearman_mu_c": round(spearman(loc[:, 0], viscosity), 3),
        "frac_logvar_at_floor": round(float((log_var <= -7.99).float().mean()), 3),
        "mu_range": [round(float(loc.min()), 3), round(float(loc.max()), 3)],
    }


def no_latent_nll(train, valid, seed) -> float:
    """Validation NLL of a decoder fitted with z fixed at 0: what the latent has to beat."""
    torch.manual_seed(seed)
    model = BAMDPModel(2, 1)
    decoder = model.decoder

    def loss(td):
        s, a, d = model.transitions(td)
        z = torch.zeros(*s.shape[:-1], 1)
        return TensorDict(loss_nll=-decoder.log_prob(s, a, z, d).mean())

    EarlyStoppedFitter(decoder, loss, FitConfig(), progress=False).fit(train, valid)
    return float(per_task_nll(model, valid, torch.zeros(valid.batch_size[0], 1)).mean())


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", default=DEFAULT_RUNS, help="variant:tasks_per_step,...")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    family = make_family("pendulum")
    data = collect_offline_dataset(family, seed=args.seed)
    train, valid = split_tasks(data, 20)
    rows = []
    for spec in args.runs.split(","):
        name, tasks_per_step = spec.split(":")
        row = run_variant(name, VARIANTS[name], train, valid, data, int(tasks_per_step), args.seed)
        rows.append(row)
        print(json.dumps(row), flush=True)
    floor = round(no_latent_nll(train, valid, args.seed), 4)
    print(json.dumps({"no_latent_valid_nll": floor}))
    return {"rows": rows, "no_latent_valid_nll": floor}


if __name__ == "__main__":
    main()
