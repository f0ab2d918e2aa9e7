"""Accuracy of the online belief updaters against the brute-force and the exact solutions.

Decoders with a real latent are fitted once per family by maximum likelihood with ``z`` = the
standardised true task parameters (pendulum: viscosity, z_dim 1; cartpole: pole mass and
length, z_dim 2). Along 200-step episodes in ``--tasks`` fresh tasks, every updater runs
batched over the tasks and is compared with

- ``exact``: F's minimiser computed independently of the updaters: the log-likelihood of the
  episode on a fine grid (4001 points, 201² for z_dim 2) and ``(loc, log_var)`` minimised by
  L-BFGS in float64 with the expectation as a dense sum over that grid; every step;
- ``brute``: ``BruteForceBelief`` of ``benchmarks/belief_reference.py`` (Adam lr 2e-3, ≤ 5000 iterations,
  patience 5, best of ``--bf-starts`` starts) at the ``--checkpoints`` steps (it restarts
  from scratch at every step, so checkpoints are exactly what it would give there).

Metrics: mean |Δloc| (over z dims), mean and max KL(method ‖ reference), and the final
distance of the belief to the task's true z in posterior stds.

    python -m studies.belief_accuracy [--tasks 10] [--bf-starts 3] [--checkpoints 10,50,200]
"""

from __future__ import annotations

import argparse
import math
import time

import torch

from benchmarks.belief_reference import BruteForceBelief
from benchmarks.belief_setup import (
    brute_force_at,
    fit_latent_decoder,
    random_policy,
    rollout,
)
from iwvi.models.belief import (
    BeliefUpdater,
    GaussianFilterBelief,
    GridBelief,
    VariationalBelief,
    gaussian_kl,
)
from iwvi.tasks import CartpoleSwingUp, ViscousPendulum


def energy_swing_up(state: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Pendulum: pump energy ``½θ̇² + 15 cos θ`` towards its upright value, PD near the top."""
    angle = torch.atan2(torch.sin(state[..., 0]), torch.cos(state[..., 0]))
    velocity = state[..., 1]
    energy = 0.5 * velocity.square() + 15.0 * torch.cos(angle)
    pump = 0.5 * (15.0 - energy) * velocity
    hold = -(10.0 * angle + 2.0 * velocity)
    return torch.where(torch.cos(angle) > 0.9, hold, pump).clamp(-2.0, 2.0).unsqueeze(-1)


def track(updater: BeliefUpdater, states: torch.Tensor, actions: torch.Tensor):
    """``(loc, log_var)`` after each step, ``[E, T, d]`` each."""
    belief = updater.init_state(states.shape[0])
    locs, log_vars = [], []
    for t in range(actions.shape[1]):
        belief = updater.update(belief, states[:, t], actions[:, t], states[:, t + 1])
        locs.append(belief["loc"])
        log_vars.append(belief["log_var"])
    return torch.stack(locs, 1), torch.stack(log_vars, 1)


def dense_free_energy(neg_log_lik, grid, loc, log_var, prior_loc, prior_log_var):
    """F(q) with E_q as a normalised dense sum over the fine ``grid`` (float64)."""
    logits = -0.5 * ((grid - loc.unsqueeze(-2)).square() / log_var.exp().unsqueeze(-2)).sum(-1)
    expected = (torch.softmax(logits, -1) * neg_log_lik).sum(-1)
    return expected + gaussian_kl(loc, log_var, prior_loc, prior_log_var)


def _smooth(values: torch.Tensor, step: float, sigmas: torch.Tensor) -> torch.Tensor:
    """Gaussian smoothing along the last dim for each std in ``sigmas``: ``[..., n] → [..., K, n]``.

    Returns ``Σ_i v_i g(z_j - z_i) / Σ_i g(z_j - z_i)``, the mean of ``v`` under the grid
    restriction of ``N(z_j, σ²)``; linear convolution by FFT.
    """
    n = values.shape[-1]
    size = 1 << (3 * n - 2).bit_length()
    offsets = (torch.arange(2 * n - 1, dtype=values.dtype) - (n - 1)) * step
    kernels = torch.exp(-0.5 * (offsets / sigmas.unsqueeze(-1)).square())
    kernel_fft = torch.fft.rfft(kernels, size)

    def conv(x):
        out = torch.fft.irfft(torch.fft.rfft(x, size).unsqueeze(-2) * kernel_fft, size)
        return out[..., n - 1 : 2 * n - 1]

    return conv(values) / conv(torch.ones_like(values)).clamp_min(1e-300)


def lattice_start(nll, grid, prior_loc, prior_log_var, num_scales: int):
    """Global minimiser of the dense F over (grid point, std lattice), z_dim 1 or 2: ``[E, d]`` ×2.

    The means run over the fine grid, the stds over ``num_scales`` log-spaced values per dim.
    """
    d = grid.shape[-1]
    n = round(grid.shape[0] ** (1 / d))
    axes = [grid[:n, 0]] if d == 1 else [grid[::n, 0], grid[:n, 1]]
    steps = [float(a[1] - a[0]) for a in axes]
    top = 2 * torch.exp(0.5 * prior_log_var)
    sigmas = [
        torch.logspace(math.log10(h), math.log10(float(top[k])), num_scales, dtype=nll.dtype)
        for k, h in enumerate(steps)
    ]
    kls = [_kl_1d(axes[k], sigmas[k], prior_loc[k], prior_log_var[k]) for k in range(d)]  # [K, n]
    locs, log_vars = [], []
    for f in nll:
        if d == 1:
            value = _smooth(f, steps[0], sigmas[0]) + kls[0]  # [K0, n0]
        else:
            inner = _smooth(f.view(n, n), steps[1], sigmas[1])  # [n0, K1, n1]
            value = _smooth(inner.permute(1, 2, 0), steps[0], sigmas[0])  # [K1, n1, K0, n0]
            value = value + kls[1][:, :, None, None] + kls[0]
        index = torch.unravel_index(value.argmin(), value.shape)
        if d == 1:
            k0, j0 = index
            locs.append(axes[0][j0].reshape(1))
            log_vars.append((2 * sigmas[0][k0].log()).reshape(1))
        else:
            k1, j1, k0, j0 = index
            locs.append(torch.stack((axes[0][j0], axes[1][j1])))
            log_vars.append(2 * torch.stack((sigmas[0][k0], sigmas[1][k1])).log())
    return torch.stack(locs), torch.stack(log_vars)


def _kl_1d(points, sigmas, prior_loc, prior_log_var):
    var = sigmas.square().unsqueeze(-1)
    prior_var = prior_log_var.exp()
    return 0.5 * (
        var / prior_var + (points - prior_loc).square() / prior_var - 1 - var.log() + prior_log_var
    )


def exact_track(net, prior, states, actions, points_per_dim, steps, others, span=6.0):
    """F's global minimiser after each step in ``steps`` (0-based), independent of the updaters.

    The episode's log-likelihood is accumulated on a fine grid; F (expectation as a dense
    sum over that grid) is searched on a (mean, std) lattice, then refined by L-BFGS in
    float64 from the lattice optimum and from the previous solution; the lower wins.
    ``others`` maps a name to ``(loc, log_var)`` at the same steps (``[E, len(steps), d]``);
    their excess free energy ``F - F_exact`` is returned too, ``[E, len(steps)]`` each.
    """
    fine = GridBelief(net, *prior, grid_size=points_per_dim, span=span, fit="moments")
    grid = fine.grid.double()
    prior_loc, prior_log_var = (p.double() for p in prior)
    num_scales = 40 if grid.shape[-1] == 1 else 10
    belief = fine.init_state(states.shape[0])
    loc, log_var = belief["loc"].double(), belief["log_var"].double()
    locs, log_vars, excess = [], [], {name: [] for name in others}
    for t in range(max(steps) + 1):
        belief = fine.update(belief, states[:, t], actions[:, t], states[:, t + 1])
        if t not in steps:
            continue
        i = steps.index(t)
        nll = -belief["log_lik"].double()
        start_loc, start_log_var = lattice_start(nll, grid, prior_loc, prior_log_var, num_scales)
        cand_loc = torch.stack((loc, start_loc), 1).requires_grad_()
        cand_log_var = torch.stack((log_var, start_log_var), 1).requires_grad_()
        opt = torch.optim.LBFGS(
            [cand_loc, cand_log_var],
            max_iter=100,
            tolerance_grad=1e-9,
            tolerance_change=1e-12,
            history_size=20,
            line_search_fn="strong_wolfe",
        )

        def free_energy(loc, log_var, nll=nll):
            return dense_free_energy(nll, grid, loc, log_var, prior_loc, prior_log_var)

        def closure(opt=opt, cand_loc=cand_loc, cand_log_var=cand_log_var, nll=nll):
            opt.zero_grad()
            value = free_energy(cand_loc, cand_log_var, nll.unsqueeze(1)).sum()
            value.backward()
            return value

        opt.step(closure)
        with torch.no_grad():
            values = free_energy(cand_loc, cand_log_var, nll.unsqueeze(1))
            best = values.argmin(1)
            rows = torch.arange(len(best))
            loc, log_var = cand_loc[rows, best].detach(), cand_log_var[rows, best].detach()
            for name, (o_loc, o_log_var) in others.items():
                value = free_energy(o_loc[:, i].double(), o_log_var[:, i].double())
                excess[name].append(value - values[rows, best])
        locs.append(loc.float())
        log_vars.append(log_var.float())
    excess = {name: torch.stack(v, 1).float() for name, v in excess.items()}
    return torch.stack(locs, 1), torch.stack(log_vars, 1), excess


def compare(loc, log_var, ref_loc, ref_log_var) -> dict[str, float]:
    kl = gaussian_kl(loc, log_var, ref_loc, ref_log_var)
    return {
        "dloc": float((loc - ref_loc).abs().mean()),
        "kl": float(kl.mean()),
        "kl_max": float(kl.max()),
    }


def updaters(net, prior) -> dict[str, BeliefUpdater]:
    """The fast updaters in their default configurations (plus grid moment matching)."""
    return {
        "grid (reverse-KL)": GridBelief(net, *prior),
        "grid (moments)": GridBelief(net, *prior, fit="moments"),
        "variational": VariationalBelief(net, *prior),
        "gaussian filter": GaussianFilterBelief(net, *prior),
    }


def run_scenario(name, family, net, standardise, policy, prior, args) -> list[dict]:
    gen = torch.Generator().manual_seed(1)
    params = family.sample_params((args.tasks,), gen)
    true_z = standardise(params)
    states, actions = rollout(family, params, policy, args.steps, seed=2)
    checkpoints = sorted({t - 1 for t in args.checkpoints if t <= args.steps})
    every = args.eval_every or (1 if family.param_dim == 1 else 5)
    steps = sorted(
        set(range(min(10, args.steps)))
        | set(range(every - 1, args.steps, every))
        | set(checkpoints)
    )
    tracks = {m: track(u, states, actions) for m, u in updaters(net, prior).items()}
    results = {m: (loc[:, steps], log_var[:, steps]) for m, (loc, log_var) in tracks.items()}
    nodes = args.bf_nodes or (5 if family.param_dim == 1 else 3)
    bf = BruteForceBelief(
        net, *prior, horizon=args.steps, num_starts=args.bf_starts, num_nodes=nodes
    )
    start = time.perf_counter()
    bf_loc, bf_log_var = brute_force_at(bf, states, actions, [t + 1 for t in checkpoints])
    bf_seconds = time.perf_counter() - start
    at_bf = [steps.index(t) for t in checkpoints]
    start = time.perf_counter()
    fine_points = 4001 if family.param_dim == 1 else 201
    ex_loc, ex_log_var, excess = exact_track(
        net,
        prior,
        states,
        actions,
        fine_points,
        steps,
        results | {"brute force": _scatter(bf_loc, bf_log_var, at_bf, len(steps))},
    )
    exact_seconds = time.perf_counter() - start
    results["brute force"] = (bf_loc, bf_log_var)
    rows = []
    for method, (loc, log_var) in results.items():
        own = at_bf if method == "brute force" else list(range(len(steps)))
        row = {"scenario": name, "method": method}
        mine = slice(None) if method == "brute force" else at_bf
        row |= {
            f"bf_{k}": v
            for k, v in compare(loc[:, mine], log_var[:, mine], bf_loc, bf_log_var).items()
        }
        row |= {
            f"ex_{k}": v
            for k, v in compare(loc, log_var, ex_loc[:, own], ex_log_var[:, own]).items()
        }
        row["ex_dF"] = float(excess[method][:, own].mean())
        final_std = torch.exp(0.5 * log_var[:, -1])
        row["final_err_std"] = float(((loc[:, -1] - true_z) / final_std).abs().mean())
        rows.append(row)
    exact_final = ((ex_loc[:, -1] - true_z) / torch.exp(0.5 * ex_log_var[:, -1])).abs().mean()
    rows.append(
        {
            "scenario": name,
            "method": "exact",
            "final_err_std": float(exact_final),
            "final_std": float(torch.exp(0.5 * ex_log_var[:, -1]).mean()),
            "seconds_exact": round(exact_seconds, 1),
            "seconds_bf": round(bf_seconds, 1),
            "eval_steps": len(steps),
        }
    )
    return rows


def _scatter(loc, log_var, index, length):
    """Values known at ``index`` placed in ``[E, length, d]`` tensors (the prior elsewhere)."""
    full_loc = torch.zeros(loc.shape[0], length, loc.shape[-1])
    full_log_var = torch.zeros_like(full_loc)
    full_loc[:, index], full_log_var[:, index] = loc, log_var
    return full_loc, full_log_var


def print_table(rows: list[dict]) -> None:
    header = (
        f"{'scenario':<32} {'method':<18} {'|Δloc| bf':>9} {'KL bf':>8} {'KLmax bf':>8} "
        f"{'|Δloc| ex':>9} {'KL ex':>8} {'KLmax ex':>8} {'ΔF ex':>8} {'|z-z*|/σ':>8}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        if r["method"] == "exact":
            print(
                f"{r['scenario']:<32} {'exact':<18} {'':>9} {'':>8} {'':>8} {'':>9} {'':>8} "
                f"{'':>8} {'':>8} {r['final_err_std']:>8.2f}  (final σ {r['final_std']:.3f}; "
                f"exact {r['seconds_exact']} s, brute force {r['seconds_bf']} s)"
            )
            continue
        print(
            f"{r['scenario']:<32} {r['method']:<18} {r['bf_dloc']:>9.4f} {r['bf_kl']:>8.4f} "
            f"{r['bf_kl_max']:>8.3f} {r['ex_dloc']:>9.4f} {r['ex_kl']:>8.4f} "
            f"{r['ex_kl_max']:>8.3f} {r['ex_dF']:>8.4f} {r['final_err_std']:>8.2f}"
        )


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", type=int, default=10)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--bf-starts", type=int, default=3, help="27 in the reference")
    parser.add_argument(
        "--eval-every",
        type=int,
        default=0,
        help="exact solution after steps 1-10 and every k-th; 0: k = 1 (z_dim 1) or 5",
    )
    parser.add_argument("--bf-nodes", type=int, default=0, help="0: 5 (z_dim 1), 3 (z_dim 2)")
    parser.add_argument(
        "--checkpoints", type=lambda s: [int(x) for x in s.split(",")], default=[5, 50, 200]
    )
    parser.add_argument(
        "--scenarios", default="pendulum-random,pendulum-energy,pendulum-wide,cartpole-random"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    pendulum, cartpole = ViscousPendulum(), CartpoleSwingUp()
    decoders = {}
    rows = []
    for scenario in args.scenarios.split(","):
        family = pendulum if scenario.startswith("pendulum") else cartpole
        if family.name not in decoders:
            decoders[family.name] = fit_latent_decoder(family)
        net, standardise = decoders[family.name]
        d = family.param_dim
        prior = (torch.zeros(d), torch.full((d,), 2 * math.log(3.0) if "wide" in scenario else 0.0))
        policy = energy_swing_up if "energy" in scenario else random_policy(family)
        label = scenario + (" (prior N(0,3²))" if "wide" in scenario else "")
        print(f"running {label} ...", flush=True)
        rows += run_scenario(label, family, net, standardise, policy, prior, args)
    print(
        f"{args.tasks} tasks × {args.steps} steps; brute force at steps {args.checkpoints} "
        f"with {args.bf_starts} starts; KL(method ‖ reference)"
    )
    print_table(rows)
    return {"rows": rows}


if __name__ == "__main__":
    main()
