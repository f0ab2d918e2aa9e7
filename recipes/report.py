"""Collects finished runs into results/ and the generated tables of docs/results.md.

First it copies every finished run under ``<runs>`` into ``results/`` (without the per-epoch
learning curves): ``<runs>/joint/<task>/seed*/results.json`` (Table 1: two-stage = iteration 1,
joint = the last iteration, paired on the same evaluation tasks) to
``results/<task>/joint_seed<k>.json``, ``<runs>/bounds/<task>/seed0/bounds.json`` (the oracle,
from recipes/bounds.py) to ``results/<task>/bounds_seed0.json`` and
``<runs>/policy_evaluation/pendulum/seed*`` (Sect. V-A) to
``results/pendulum/policy_evaluation_seed<k>.json``. The tables are then made from
``results/``, so runs recorded there earlier count even when their run directories are gone.
It copies the paper's figures from the seed-0 runs to ``docs/figures/`` and rewrites the part
of docs/results.md between the ``<!-- generated:begin -->`` and ``<!-- generated:end -->``
markers; the text around them is left as written.

    python recipes/report.py                # from ./runs
    python recipes/report.py --runs /elsewhere/runs
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- generated:begin -->", "<!-- generated:end -->"
TASKS = ("pendulum", "cartpole")
PAPER = {"pendulum": (-53.99, -11.26), "cartpole": (-58.49, -17.77)}
"""Table 1 of the paper: (two-stage, joint), mean over 5 seeds."""
FIGURES = {
    # (run kind, task, figure in the run dir) -> name under docs/figures
    ("policy_evaluation", "pendulum", "fig1_standard_vi_behaviour.png"): "fig1_standard_vi.png",
    ("policy_evaluation", "pendulum", "fig2_iw_vi_behaviour.png"): "fig2_iw_vi.png",
    ("policy_evaluation", "pendulum", "fig3_log_w.png"): "fig3_log_w.png",
    (
        "policy_evaluation",
        "pendulum",
        "fig4_standard_vi_mu_vs_viscosity.png",
    ): "fig4_mu_standard_vi.png",
    ("policy_evaluation", "pendulum", "fig5_iw_vi_mu_vs_viscosity.png"): "fig5_mu_iw_vi.png",
    ("joint", "pendulum", "it1_evaluation_trajectories.png"): "fig6_two_stage_trajectories.png",
    ("joint", "pendulum", "it2_evaluation_trajectories.png"): "fig7_joint_trajectories.png",
    ("joint", "cartpole", "it1_evaluation_trajectories.png"): "cartpole_two_stage_trajectories.png",
    ("joint", "cartpole", "it2_evaluation_trajectories.png"): "cartpole_joint_trajectories.png",
}


def mean_se(values: list[float]) -> tuple[float, float]:
    """Mean and standard error (``nan`` error for one value).

    Example:
        >>> mean_se([1.0, 3.0])
        (2.0, 1.0)
    """
    n = len(values)
    mean = sum(values) / n
    if n < 2:
        return mean, math.nan
    var = sum((v - mean) ** 2 for v in values) / (n - 1)
    return mean, math.sqrt(var / n)


def fmt(mean: float, se: float | None = None) -> str:
    """``−9.43 ± 0.41`` (a real minus sign; no ``±`` without an error)."""
    text = f"{mean:.2f}".replace("-", "−")
    if se is not None and math.isfinite(se):
        text += f" ± {se:.2f}"
    return text


def _load(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.exists() else None


def _seed_dirs(root: Path) -> list[tuple[int, Path]]:
    found = [(int(p.name[4:]), p) for p in root.glob("seed*") if p.name[4:].isdigit()]
    return sorted(found)


def _recorded(results: Path, task: str, kind: str) -> list[tuple[int, dict]]:
    """``(seed, result)`` of every ``results/<task>/<kind>_seed<k>.json``, by seed."""
    prefix = f"{kind}_seed"
    found = []
    for path in (results / task).glob(f"{prefix}*.json"):
        seed = path.stem[len(prefix) :]
        if seed.isdigit():
            found.append((int(seed), json.loads(path.read_text())))
    return sorted(found, key=lambda item: item[0])


def _copy_result(result: dict, dest: Path) -> None:
    dest.parent.mkdir(parents=True, exist_ok=True)
    slim = {k: v for k, v in result.items() if k != "curves"}
    dest.write_text(json.dumps(slim, indent=1) + "\n")


def collect(runs: Path, out_results: Path) -> None:
    """Copies every finished run under ``runs`` into ``out_results`` (see the module doc)."""
    for task in TASKS:
        for seed, path in _seed_dirs(runs / "joint" / task):
            result = _load(path / "results.json")
            if result is not None and "joint_return" in result:
                _copy_result(result, out_results / task / f"joint_seed{seed}.json")
        bounds = _load(runs / "bounds" / task / "seed0" / "bounds.json")
        if bounds is not None:
            _copy_result(bounds, out_results / task / "bounds_seed0.json")
    for seed, path in _seed_dirs(runs / "policy_evaluation" / "pendulum"):
        result = _load(path / "results.json")
        if result is not None and "iw_vi" in result.get("prediction", {}):
            _copy_result(result, out_results / "pendulum" / f"policy_evaluation_seed{seed}.json")


def table1(results: Path) -> list[str]:
    lines = ["## Table 1 (generated)", ""]
    lines += [
        "Discounted return (γ = 0.99) over 100 fresh real tasks per seed, deterministic policy,",
        "online belief. Cells: mean over seeds ± standard error across seeds. Paired: joint −",
        "two-stage on the same tasks, per seed, then mean ± standard error across seeds.",
        "Gap closed: (return − random) / (oracle − random).",
        "",
        "| task | seeds | random | two-stage | joint | paired joint − two-stage | oracle (seed 0) "
        "| gap closed: two-stage / joint | paper two-stage / joint |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    per_seed = ["", "### Per seed", ""]
    per_seed += [
        "| task | seed | two-stage | joint | paired | κ̃ it1 / it2 | wall time (min) |",
        "|---|---|---|---|---|---|---|",
    ]
    for task in TASKS:
        rows = _recorded(results, task, "joint")
        bounds = _load(results / task / "bounds_seed0.json")
        if not rows:
            lines.append(f"| {task} | 0 | | not run yet | | | | | |")
            continue
        two = [r["two_stage_return"] for _, r in rows]
        joint = [r["joint_return"] for _, r in rows]
        paired = [r["paired_difference"]["mean"] for _, r in rows]
        random_ = [r["bounds"]["random"]["mean"] for _, r in rows if "random" in r["bounds"]]
        oracle = bounds["oracle"]["mean"] if bounds and "oracle" in bounds else None
        r_mean = mean_se(random_)[0] if random_ else math.nan
        gap = "—"
        if oracle is not None and random_:
            span = oracle - r_mean
            gap = f"{(mean_se(two)[0] - r_mean) / span:.2f} / {(mean_se(joint)[0] - r_mean) / span:.2f}"
        paper = " / ".join(fmt(v) for v in PAPER[task])
        lines.append(
            f"| {task} | {len(rows)} | {fmt(r_mean)} | {fmt(*mean_se(two))} | "
            f"**{fmt(*mean_se(joint))}** | {fmt(*mean_se(paired))} | "
            f"{fmt(oracle) if oracle is not None else '—'} | {gap} | {paper} |"
        )
        for seed, r in rows:
            its = r["iterations"]
            kappas = " / ".join(f"{its[k]['kappa']:.2e}" for k in ("1", "2") if k in its)
            p = r["paired_difference"]
            per_seed.append(
                f"| {task} | {seed} | {fmt(r['two_stage_return'])} | {fmt(r['joint_return'])} | "
                f"{fmt(p['mean'], p['stderr'])} | {kappas} | {r['total_seconds'] / 60:.1f} |"
            )
    return lines + per_seed


def policy_evaluation(results: Path) -> list[str]:
    lines = ["", "## Policy evaluation (generated)", ""]
    lines += [
        "Target policy: swing-up with a PD catch designed for zero viscosity, from (π, 0), in",
        "each of the 100 offline tasks. Return error: |predicted − real| discounted return per",
        "task (prediction = mean of 8 model samples with z = μ_m), averaged over the 100 tasks.",
        "",
        "| seed | return MAE, standard VI | return MAE, IW-VI | RMSE standard / IW | "
        "Spearman ρ(μ, viscosity), absolute (the sign of z is arbitrary): standard / IW |",
        "|---|---|---|---|---|",
    ]
    maes = {"standard_vi": [], "iw_vi": []}
    for seed, result in _recorded(results, "pendulum", "policy_evaluation"):
        pred = result["prediction"]
        for label in maes:
            maes[label].append(pred[label]["return_mae"])
        spearman = result.get("encoder_spearman", {})
        fits = sorted(spearman, key=lambda name: ("iw" in name, name))
        rho = (
            f"{abs(spearman[fits[0]]['z0_vs_viscosity']):.2f} / "
            f"{abs(spearman[fits[-1]]['z0_vs_viscosity']):.2f}"
            if fits
            else "—"
        )
        lines.append(
            f"| {seed} | {pred['standard_vi']['return_mae']:.2f} | {pred['iw_vi']['return_mae']:.2f} "
            f"| {pred['standard_vi']['return_rmse']:.2f} / {pred['iw_vi']['return_rmse']:.2f} | {rho} |"
        )
    if maes["iw_vi"]:
        lines.append(
            f"| **mean ± s.e.** | **{fmt(*mean_se(maes['standard_vi']))}** | "
            f"**{fmt(*mean_se(maes['iw_vi']))}** | | |"
        )
    else:
        lines.append("| not run yet | | | | |")
    return lines


def copy_figures(runs: Path, dest: Path) -> list[str]:
    """Copies each paper figure from the lowest-numbered finished seed that has it (a run
    still going has figures of its first phases but no ``results.json``)."""
    lines = ["", "## Figures (generated)", ""]
    dest.mkdir(parents=True, exist_ok=True)
    for (kind, task, name), target in FIGURES.items():
        finished = [
            (s, p) for s, p in _seed_dirs(runs / kind / task) if (p / "results.json").exists()
        ]
        sources = [(seed, p / "figures" / name) for seed, p in finished]
        found = [(seed, source) for seed, source in sources if source.exists()]
        if found:
            seed, source = found[0]
            shutil.copyfile(source, dest / target)
            lines.append(f"- [{target}](figures/{target}) ({kind}, {task}, seed {seed}: `{name}`)")
        elif (dest / target).exists():
            lines.append(f"- [{target}](figures/{target}) ({kind}, {task}: an earlier report's)")
    return lines


def write_section(doc: Path, lines: list[str]) -> None:
    """Replaces the generated section of ``doc`` (appends one if the markers are absent)."""
    text = doc.read_text() if doc.exists() else "# Results\n"
    block = "\n".join([BEGIN, *lines, END])
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        text = head + block + rest.split(END, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    doc.write_text(text)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=REPO / "runs")
    parser.add_argument("--results", type=Path, default=REPO / "results")
    parser.add_argument("--doc", type=Path, default=REPO / "docs" / "results.md")
    args = parser.parse_args(argv)
    if not args.runs.is_dir():
        raise SystemExit(f"--runs {args.runs}: not a directory")
    collect(args.runs, args.results)
    lines = table1(args.results)
    lines += policy_evaluation(args.results)
    lines += copy_figures(args.runs, args.doc.parent / "figures")
    write_section(args.doc, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
