"""β⁰ at M = 1,000 tasks: the VampPrior against the single Gaussian and the exact mixture.

Pendulum: ``M`` tasks × ``N`` transitions (uniform-random policy), a VAE fitted briefly
(``fit_vae``, a small budget), every task encoded. The exact aggregate posterior of the
training tasks, ``(1/M') Σ_m q(z|D_m)`` (``M'`` = the tasks other than the held-out ones), is
the target; the candidates are its Gaussian fit (the default β⁰) and VampPriors of ``K``
pseudo-input sets fitted to the same tasks. For each candidate:

- held-out log-likelihood: ``mean log β⁰(z)``, ``z ~ q(z|D_m)`` of the held-out tasks;
- ``KL(exact ‖ β⁰)`` on a fine grid (4,096 points over the belief grid's range);
- the belief it gives: grid belief (reverse-KL fit) of each held-out task after ``t``
  of its transitions, against the belief under the exact prior (KL of the Gaussians);
- time to evaluate the prior on the belief grid (64 points; once per prior refit) and the
  bytes of its largest intermediate ``[G, K, d]``, and the fit time of the VampPrior.

The summary rows compare each VampPrior (ours) with the Gaussian fit (baseline): held-out
likelihood ratio ``exp(Δ mean log β⁰)`` and ``KL`` ratio; and with the exact mixture for the
grid-evaluation time. Contended 2-core machine: times are best-of-repeats.

    python -m studies.vamp_prior [--tasks 1000 --transitions 100 --vae-epochs 60]
"""

from __future__ import annotations

import argparse
import math
import time

import torch

from benchmarks.common import peak_rss_mb, print_table, setup
from iwvi.data import collect_offline_dataset, split_tasks
from iwvi.models import BAMDPModel, GaussianMixture, GridBelief, aggregate_posterior_gaussian
from iwvi.models.belief import gaussian_kl
from iwvi.tasks import ViscousPendulum
from iwvi.trainers import FitConfig, fit_vae, fit_vamp_prior


def grid_eval_seconds(density, grid: torch.Tensor, repeats: int = 20) -> float:
    """Best time of one evaluation of ``density`` on ``grid``."""
    best = math.inf
    with torch.no_grad():
        for _ in range(repeats):
            start = time.perf_counter()
            density(grid)
            best = min(best, time.perf_counter() - start)
    return best


@torch.no_grad()
def belief_trajectory(model, prior, data, steps) -> dict[int, tuple[torch.Tensor, torch.Tensor]]:
    """The grid belief of every task of ``data`` after each of ``steps`` transitions."""
    loc, log_var, density = prior
    updater = GridBelief(model.decoder, loc, log_var, prior_density=density)
    belief = updater.init_state(data.batch_size[0])
    out = {}
    for t in range(max(steps)):
        step = data[:, t]
        belief = updater.update(
            belief, step["observation"], step["action"], step["next", "observation"]
        )
        if t + 1 in steps:
            out[t + 1] = (belief["loc"], belief["log_var"])
    return out


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=int, default=1000)
    parser.add_argument("--transitions", type=int, default=100)
    parser.add_argument("--held-out", type=int, default=200)
    parser.add_argument("--vae-epochs", type=int, default=60)
    parser.add_argument("--components", default="8,16,32")
    parser.add_argument("--belief-steps", default="1,5,20")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    setup()
    torch.manual_seed(args.seed)
    family = ViscousPendulum()
    start = time.perf_counter()
    data = collect_offline_dataset(family, args.tasks, args.transitions, seed=args.seed)
    nh = args.held_out
    held_out, fitted = data[:nh], data[nh:]  # held-out tasks: never seen by any fit
    train, valid = split_tasks(fitted, max(1, len(fitted) // 10))  # (the rest, the first)
    model = BAMDPModel(family.state_dim, family.action_dim)
    vae_fit = FitConfig(patience=args.vae_epochs, max_epochs=args.vae_epochs, tasks_per_step=32)
    vae = fit_vae(model, train, valid, vae_fit, progress=False)
    with torch.no_grad():
        loc, log_var = model.encode(data)
    print(
        f"data + VAE ({vae.epochs} epochs, valid loss {vae.best_valid_loss:.3g}): "
        f"{time.perf_counter() - start:.1f} s; encodings: loc in "
        f"[{float(loc.min()):.2f}, {float(loc.max()):.2f}], mean σ "
        f"{float(log_var.mul(0.5).exp().mean()):.3f}"
    )
    exact = GaussianMixture(loc[nh:], log_var[nh:])
    g_loc, g_log_var = aggregate_posterior_gaussian(loc[nh:], log_var[nh:])
    gaussian = GaussianMixture(g_loc[None], g_log_var[None])
    candidates = {"gaussian fit": (gaussian, 0.0), f"exact mixture (M={len(fitted)})": (exact, 0.0)}
    for k in (int(c) for c in args.components.split(",")):
        fit_start = time.perf_counter()
        mixture, result = fit_vamp_prior(
            model.encoder,
            data[nh:],
            loc[nh:],
            log_var[nh:],
            num_components=k,
            num_validation=len(valid),
            seed=args.seed,
        )
        print(f"VampPrior K={k}: {result.epochs} epochs (best {result.best_epoch})")
        candidates[f"VampPrior K={k}"] = (mixture, time.perf_counter() - fit_start)

    generator = torch.Generator().manual_seed(args.seed + 1)
    noise = torch.randn(16, nh, loc.shape[-1], generator=generator)
    z_held_out = loc[:nh] + log_var[:nh].mul(0.5).exp() * noise
    probe = GridBelief(model.decoder, g_loc, g_log_var)  # the belief grid (64 points)
    low, high = probe.grid.min(0).values, probe.grid.max(0).values
    fine = torch.linspace(float(low[0]), float(high[0]), 4096).unsqueeze(-1)
    log_exact = torch.log_softmax(exact(fine), 0)
    steps = [int(s) for s in args.belief_steps.split(",")]
    reference = belief_trajectory(model, (*exact.moments(), exact), held_out, steps)

    detail = []
    for name, (density, fit_seconds) in candidates.items():
        with torch.no_grad():
            log_q = torch.log_softmax(density(fine), 0)
            kl = float((log_exact.exp() * (log_exact - log_q)).sum())
            ll = float(density(z_held_out).mean())
        prior = (*density.moments(), None if density is gaussian else density)
        beliefs = belief_trajectory(model, prior, held_out, steps)
        row = {
            "prior": name,
            "components": density.num_components,
            "held_out_ll": ll,
            "kl_to_exact": kl,
            "grid_eval_us": 1e6 * grid_eval_seconds(density, probe.grid),
            "grid_eval_kb": probe.num_points * density.num_components * loc.shape[-1] * 4 / 1024,
            "fit_s": fit_seconds,
        }
        for t in steps:
            ref_loc, ref_log_var = reference[t]
            b_loc, b_log_var = beliefs[t]
            row[f"belief_kl_t{t}"] = float(
                gaussian_kl(ref_loc, ref_log_var, b_loc, b_log_var).mean()
            )
        detail.append(row)
    columns = list(detail[0])
    print_table(detail, columns)
    by_name = {row["prior"]: row for row in detail}
    base, ex = by_name["gaussian fit"], by_name[f"exact mixture (M={len(fitted)})"]
    rss = peak_rss_mb()
    rows = []
    for row in detail:
        if not row["prior"].startswith("VampPrior"):
            continue
        name = row["prior"]
        rows += [
            {
                "figure": f"{name}: held-out likelihood per encoding (exp mean log β⁰)",
                "ours": math.exp(row["held_out_ll"]),
                "baseline": math.exp(base["held_out_ll"]),
                "ratio": math.exp(row["held_out_ll"] - base["held_out_ll"]),
                "baseline_is": "Gaussian fit",
                "peak_rss_mb": rss,
            },
            {
                "figure": f"{name}: KL(exact ‖ β⁰) on a grid (nats)",
                "ours": row["kl_to_exact"],
                "baseline": base["kl_to_exact"],
                "ratio": row["kl_to_exact"] / base["kl_to_exact"],
                "baseline_is": "Gaussian fit",
                "peak_rss_mb": rss,
            },
            {
                "figure": f"{name}: evaluation on the 64-point belief grid (µs)",
                "ours": row["grid_eval_us"],
                "baseline": ex["grid_eval_us"],
                "ratio": ex["grid_eval_us"] / row["grid_eval_us"],
                "baseline_is": f"exact {ex['components']}-component mixture",
                "peak_rss_mb": rss,
            },
        ]
    print_table(rows, ["figure", "ours", "baseline", "ratio", "baseline_is", "peak_rss_mb"])
    return rows


if __name__ == "__main__":
    main()
