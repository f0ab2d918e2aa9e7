"""The tables of the studies that change one thing of a run: the ablations of a task, the
plain model at a larger planning budget against a run of more outer iterations, every MM
step's halves, and the penalty checks (``results/penalty_check/<task>/*.json``)."""

from __future__ import annotations

import json
from pathlib import Path

from reporting.joint_tables import commit_cell, header, iteration_minutes, mm_cell
from reporting.layout import (
    ABLATION,
    DEFAULT,
    ORACLE,
    oracle,
    paper_family,
    recorded_runs,
    studies_named,
)
from reporting.numbers import (
    fmt,
    joint_iteration,
    joint_return,
    mean_return,
    mean_se,
    paired,
    task_returns,
    two_stage_return,
    verdict,
)

__all__ = [
    "ABLATION_COLUMNS",
    "PENALTY_CHECK",
    "ablation_table",
    "budget_table",
    "gap_closed",
    "iterations_of",
    "mm_table",
    "penalty_tables",
    "run_label",
    "seed_oracle",
    "study_rows",
]

PENALTY_CHECK = "penalty_check"
"""``results/penalty_check/<task>/<name>.json``: what ``recipes/penalty_check.py --out`` wrote."""

_NOT_SETTINGS = (
    *("task=", "seed=", "threads=", "run_dir=", "'run_dir=", "progress=", "logger."),
    *("checkpoint_every=", "hooks=", "overwrite="),
)
"""Overrides that change how a run is watched or where it lives, not what it does."""


def run_label(result: dict, study: str) -> str:
    """The overrides a run was started with, besides its task, seed and the runtime-only
    settings (threads, run directory, progress, logger, checkpoints, hooks, overwrite;
    ``preset=default`` where none; the study's name for a run without provenance).

    Example:
        >>> cmd = "recipes/joint_opt.py task=halfcheetah seed=0 penalty.c=10.0 threads=1"
        >>> run_label({"provenance": {"command": cmd}}, "ablation_c10")
        '`penalty.c=10.0`'
    """
    command = result.get("provenance", {}).get("command")
    if not command:
        return f"`{study}`"
    settings = [w for w in command.split()[1:] if not w.startswith(_NOT_SETTINGS)]
    return " ".join(f"`{w}`" for w in settings) or "`preset=default`"


def iterations_of(result: dict) -> int:
    """How many outer iterations the run evaluated."""
    return sum("eval" in it for it in result.get("iterations", {}).values())


def seed_oracle(
    results: Path, study: str, task: str, seed: int, result: dict
) -> tuple[float, str] | None:
    """The oracle a run's gap is closed against, and which: the seed's own oracle where it has
    one (the study's, else the shared one for the paper's family), else the mean over the
    oracle's seeds; ``None`` without any."""
    shared = paper_family(task, [(seed, result)])
    roots = (results / study, results / ORACLE) if shared else (results / study,)
    for root in dict.fromkeys(roots):
        own = dict(recorded_runs(root, task, "bounds"))
        if seed in own and "oracle" in own[seed]:
            return own[seed]["oracle"]["mean"], f"seed {seed}'s"
    bound = oracle(results, study, task, shared=shared)
    return None if bound is None else (bound[0], f"mean of {bound[2]}")


def gap_closed(
    results: Path, study: str, task: str, result: dict, value: float, seed: int | None = None
) -> float | None:
    """``(value − random) / (oracle − random)`` of one run (``None`` without an oracle): the
    mean oracle, or with ``seed`` :func:`seed_oracle`'s."""
    if seed is None:
        bound = oracle(results, study, task, shared=paper_family(task, [(0, result)]))
        top = None if bound is None else bound[0]
    else:
        found = seed_oracle(results, study, task, seed, result)
        top = None if found is None else found[0]
    random_ = result.get("bounds", {}).get("random", {}).get("mean")
    if top is None or random_ is None:
        return None
    return (value - random_) / (top - random_)


def _gap_cell(results: Path, study: str, task: str, seed: int, r: dict) -> str:
    """Gap closed by two-stage / joint against :func:`seed_oracle`, and that oracle."""
    found = seed_oracle(results, study, task, seed, r)
    if found is None:
        return "— | —"
    values = (two_stage_return(r), joint_return(r))
    gaps = " / ".join(fmt(gap_closed(results, study, task, r, v, seed)) for v in values)
    return f"{gaps} | {fmt(found[0])} ({found[1]})"


def _bias(r: dict, k: str) -> str:
    bias = r["iterations"].get(k, {}).get("return_error", {}).get("return_bias")
    return "—" if bias is None else fmt(bias, signed=True)


def _objective(r: dict, k: str) -> str:
    value = r["iterations"].get(k, {}).get("planning", {}).get("objective")
    return "—" if value is None else f"{value:.1f}"


ABLATION_COLUMNS = (
    *("run", "seed", "two-stage", "joint", "paired joint − two-stage"),
    *("gap closed: two-stage / joint", "oracle the gap uses"),
    "model return bias: two-stage → joint policy",
    *("in-model objective per iteration", "MM step: model + policy = iteration", "minutes"),
    "commit",
)


def study_rows(results: Path, task: str, prefix: str) -> list[tuple[str, int, dict]]:
    """``(study, seed, joint result)`` of every run of the ``results/<prefix>*/<task>/``
    studies, after the ``preset=default`` runs of the same seeds (the same data and evaluation
    tasks); empty when no such study has a run.

    Example:
        >>> study_rows(Path("/nonexistent"), "halfcheetah", "ablation_")
        []
    """
    studies = [
        s for s in studies_named(results, prefix) if recorded_runs(results / s, task, "joint")
    ]
    if not studies:
        return []
    runs = {s: recorded_runs(results / s, task, "joint") for s in studies}
    seeds = {seed for found in runs.values() for seed, _ in found}
    rows = [(DEFAULT, seed, r) for seed, r in recorded_runs(results / DEFAULT, task, "joint")]
    rows = [row for row in rows if row[1] in seeds]
    return rows + [(s, seed, r) for s in studies for seed, r in runs[s]]


def ablation_table(results: Path, task: str) -> list[str]:
    """One row per run of every ``results/ablation_*/<task>/`` study, after the
    ``preset=default`` runs of the same seeds (the same data and evaluation tasks)."""
    rows = study_rows(results, task, ABLATION)
    if not rows:
        return []
    lines = header(ABLATION_COLUMNS)
    for study, seed, r in rows:
        its = sorted(r["iterations"], key=int)
        last = joint_iteration(r)
        mm = "; ".join(mm_cell(r["iterations"][k]) for k in its[1:] if "mm" in r["iterations"][k])
        mean, se = paired(r)
        minutes = sum(iteration_minutes(r, k) for k in its)
        lines.append(
            f"| {run_label(r, study)} | {seed} | {fmt(two_stage_return(r), signed=True)} | "
            f"{fmt(joint_return(r), signed=True)} | {fmt(mean, se, signed=True)} "
            f"({verdict(mean, se)}) | {_gap_cell(results, study, task, seed, r)} | "
            f"{_bias(r, '1')} → {_bias(r, last)} | "
            f"{' → '.join(_objective(r, k) for k in its)} | {mm or '—'} | {minutes:.1f} | "
            f"{commit_cell(r)} |"
        )
    return lines


def _cumulative_planning(result: dict) -> dict[str, float]:
    """Transitions of planning up to and including each outer iteration."""
    total, out = 0.0, {}
    for k in sorted(result["iterations"], key=int):
        total += result["iterations"][k].get("planning", {}).get("transitions", 0.0)
        out[k] = total
    return out


def budget_table(results: Path, studies: list[str], task: str) -> list[str]:
    """Each single-iteration run of ``studies`` (the plain model, one planning phase) against
    every iteration of the runs of more than two outer iterations on the same seed and tasks:
    real return, gap closed, and the iteration's paired difference to it at each cumulative
    planning budget."""
    controls = [
        (s, seed, r)
        for s in studies
        for seed, r in recorded_runs(results / s, task, "joint")
        if iterations_of(r) == 1
    ]
    if not controls:
        return []
    longer = [
        (s, seed, r)
        for s in studies_named(results, "")
        for seed, r in recorded_runs(results / s, task, "joint")
        if iterations_of(r) > 2
    ]
    columns = ("plain model, one phase", "seed", "planning", "real return", "gap closed")
    columns += ("run compared", "iteration", "planning so far", "paired: iteration − plain model")
    lines = header(columns)
    for study, seed, control in controls:
        base = task_returns(control, "1")
        transitions = control["iterations"]["1"]["planning"]["transitions"]
        real = mean_return(control, "1")
        gap = gap_closed(results, study, task, control, real, seed)
        head = (
            f"| `{study}` | {seed} | {transitions / 1000:.0f}k | {fmt(real)} | "
            f"{'—' if gap is None else fmt(gap)} |"
        )
        same = control["bounds"]["random"]["per_task"]
        for other, other_seed, r in longer:
            if other_seed != seed or r["bounds"]["random"]["per_task"] != same:
                continue
            for k, budget in _cumulative_planning(r).items():
                mine = task_returns(r, k)
                mean, se = mean_se([a - b for a, b in zip(mine, base, strict=True)])
                lines.append(
                    f"{head} `{other}` | {k} | {budget / 1000:.0f}k | "
                    f"{fmt(mean, se, signed=True)} ({verdict(mean, se).replace('joint', 'iteration')}) |"
                )
    return lines


def mm_table(results: Path, studies: list[str], tasks: tuple[str, ...]) -> list[str]:
    """Every MM step that recorded both halves, in ``studies``: the model step, the policy
    step and the whole iteration, each ± its s.e., and what was kept."""
    columns = ("study", "task", "seed", "iteration", "model step", "policy step")
    columns += ("whole iteration", "MM step: model + policy = iteration")
    lines = header(columns)
    found = False
    for study in studies:
        for task in tasks:
            for seed, r in recorded_runs(results / study, task, "joint"):
                for k in sorted(r["iterations"], key=int)[1:]:
                    mm = r["iterations"][k].get("mm", {})
                    if "model_step" not in mm:
                        continue
                    found = True
                    cells = [
                        fmt(mm[f"{half}_step"], mm.get(f"{half}_step_stderr"), signed=True)
                        for half in ("model", "policy", "iteration")
                    ]
                    lines.append(
                        f"| `{study}` | {task} | {seed} | {k} | {' | '.join(cells)} | "
                        f"{mm_cell(r['iterations'][k])} |"
                    )
    return lines if found else []


_SIGNALS = (
    ("u_hat", "û"),
    ("decoder_sigma", "decoder spread"),
    ("ensemble_disagreement", "disagreement"),
    ("log_ratio", "log ŵ"),
)


def _run_of(results: Path, path: str) -> tuple[str, str, int, dict]:
    """``(study, task, seed, its recorded result)`` of a run directory
    ``runs/joint[/<study>]/<task>/seed<k>`` named in a penalty check."""
    parts = Path(path).parts
    seed, task = int(parts[-1][4:]), parts[-2]
    study = parts[-3] if parts[-3] != "joint" else DEFAULT
    found = dict(recorded_runs(results / study, task, "joint"))
    return study, task, seed, found.get(seed, {})


def penalty_tables(results: Path, task: str) -> list[str]:
    """Per penalty check of ``task``: for each run it read, the share of the simulated pairs
    above the offline 99th NLL percentile, û and the true NLL (minus h̃_min) on the data and at
    the simulated pairs, the penalty the planner paid against one at the true NLL, and each
    error signal's Spearman ρ and AUROC with the true NLL at the simulated pairs."""
    folder = results / PENALTY_CHECK / task
    lines: list[str] = []
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        check = json.loads(path.read_text())
        config = check.get("provenance", {}).get("config", {})
        lines += [
            "",
            f"#### `{path.relative_to(results.parent).as_posix()}`",
            "",
            f"{config.get('ensemble', '?')} ensemble members of "
            f"{config.get('ensemble_steps', 0):,} minibatches at a learning rate of "
            f"{config.get('ensemble_lr', '?')}; commit {commit_cell(check)}.",
            "",
        ]
        columns = ("run", "seed", "simulated pairs above the offline p99")
        columns += ("NLL / û on the data", "NLL / û at the simulated pairs")
        columns += ("penalty paid / at the true NLL",)
        columns += tuple(f"{name}: ρ / AUROC" for _, name in _SIGNALS)
        columns += ("log ŵ rise", "members' offline NLL − the decoder's")
        lines += header(columns)
        for run_dir, s in check["runs"].items():
            study, _, seed, result = _run_of(results, run_dir)
            signals = [
                f"{fmt(s[f'signals/{key}/spearman'], signed=True)} / "
                f"{fmt(s[f'signals/{key}/auroc'])}"
                if f"signals/{key}/auroc" in s
                else "—"
                for key, _ in _SIGNALS
            ]
            lines.append(
                f"| {run_label(result, study)} | {seed} | "
                f"{fmt(s['simulated/share_above_offline_p99'])} | "
                f"{fmt(s['offline/nll_mean'])} / {fmt(s['offline/u_mean'])} | "
                f"{fmt(s['simulated/nll_mean'])} / {fmt(s['simulated/u_mean'])} | "
                f"{fmt(s['simulated/penalty_paid'], signed=True)} / "
                f"{fmt(s['simulated/penalty_at_true_nll'], signed=True)} | "
                f"{' | '.join(signals)} | {fmt(s.get('signals/log_ratio/rise', float('nan')), signed=True)} | "
                f"{fmt(s.get('signals/ensemble_disagreement/offline_nll_vs_decoder', float('nan')))} |"
            )
    return lines
