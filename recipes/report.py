"""Collects finished runs into results/ and the generated tables of docs/results.md.

First it copies every finished run under ``<runs>`` into ``results/`` (without the per-epoch
learning curves), by *study*: ``default`` (``preset=default``: run_dir
``runs/<name>/<task>/seed<k>``), ``paper`` (``preset=paper``: ``runs/<name>/paper/<task>/seed<k>``)
or a covariate-shift regime ``shift_*`` (``recipes/config/shift/``):
``<runs>/joint[/<study>]/<task>/seed<k>/results.json`` (two-stage = iteration 1, joint = the
last, paired on the same evaluation tasks) to ``results/<study>/<task>/joint_seed<k>.json``;
``<runs>/bounds[/paper]/<task>/seed<k>/bounds.json`` (the oracle, recipes/bounds.py) to
``results[/paper]/<task>/bounds_seed<k>.json`` (a study without its own uses ``results/<task>``'s);
``<runs>/policy_evaluation[/<study>]/pendulum/seed<k>`` (Sect. V-A) to
``results/<study>/pendulum/policy_evaluation_seed<k>.json``. The runs in
``results/superseded/<task>/`` were made before the monotone MM loop; they are reported last.

The tables are made from ``results/`` (runs recorded there earlier count even when their run
directories are gone). It copies the paper's figures from the seed-0 runs to ``docs/figures/``,
draws the plain model's error where the two-stage policy goes (every study, from ``results/``)
as ``docs/figures/two_stage_return_error.png`` and rewrites docs/results.md between the
``<!-- generated:begin/end -->`` markers.

    python recipes/report.py                # from ./runs
    python recipes/report.py --runs /elsewhere/runs
    python recipes/report.py --runs runs /other/checkout/runs    # runs in several folders
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
from collections.abc import Callable
from pathlib import Path

from iwvi.evaluation.figures import plot_return_error_grid

REPO = Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- generated:begin -->", "<!-- generated:end -->"
TASKS = ("pendulum", "cartpole")
SHIFT = "shift_"
"""Covariate-shift regimes: the study directories whose name starts with this."""
DEFAULT = "default"
"""The study of ``preset=default`` runs (their run directories name no study)."""
SUPERSEDED = "superseded"
"""The study of the runs made before the monotone MM loop (``results/superseded/<task>/``)."""
SUPERSEDED_NOTE = (
    "Superseded: made at the defaults of b9dc89a (joint runs) and 0d80c14 (policy evaluation),"
    " before the monotone MM loop, SAC angle features and episode occupancy data"
)
PAPER = {"pendulum": (-53.99, -11.26), "cartpole": (-58.49, -17.77)}
"""Table 1 of the paper: (two-stage, joint), mean over 5 seeds."""
PE = "policy_evaluation"
_DEFAULT_FIGURES = {
    # (run kind, task, figure in the run dir) -> name under docs/figures
    (PE, "pendulum", "fig1_standard_vi_behaviour.png"): "fig1_standard_vi.png",
    (PE, "pendulum", "fig2_iw_vi_behaviour.png"): "fig2_iw_vi.png",
    (PE, "pendulum", "fig3_log_w.png"): "fig3_log_w.png",
    (PE, "pendulum", "fig4_standard_vi_mu_vs_viscosity.png"): "fig4_mu_standard_vi.png",
    (PE, "pendulum", "fig5_iw_vi_mu_vs_viscosity.png"): "fig5_mu_iw_vi.png",
    ("joint", "pendulum", "it1_evaluation_trajectories.png"): "fig6_two_stage_trajectories.png",
    ("joint", "pendulum", "it2_evaluation_trajectories.png"): "fig7_joint_trajectories.png",
    ("joint", "cartpole", "it1_evaluation_trajectories.png"): "cartpole_two_stage_trajectories.png",
    ("joint", "cartpole", "it2_evaluation_trajectories.png"): "cartpole_joint_trajectories.png",
}


def figures_of(studies: tuple[str, ...]) -> dict[tuple[str, str, str], str]:
    """The paper's figures of ``preset=default`` runs, and of each study in ``studies`` as
    ``<name>_<study>.png``: ``(run kind, study/task, figure in the run dir) -> docs name``.

    Example:
        >>> figures_of(("paper",))[("joint", "paper/pendulum", "it2_evaluation_trajectories.png")]
        'fig7_joint_trajectories_paper.png'
    """
    figures = dict(_DEFAULT_FIGURES)
    for study in studies:
        for (kind, task, name), target in _DEFAULT_FIGURES.items():
            figures[kind, f"{study}/{task}", name] = target.replace(".png", f"_{study}.png")
    return figures


SUMMARY_COLUMNS = (
    *("task", "seeds", "random", "two-stage", "joint", "paired joint − two-stage"),
    *("joint better / tie / worse", "oracle (seeds)", "gap closed: two-stage / joint"),
)
SEED_COLUMNS = (
    *("task", "seed", "two-stage", "joint", "paired", "verdict", "model return MAE it1 / it2"),
    *("model return bias it1 / it2", "MM step: model + policy = iteration", "κ̃ it1 / it2"),
    *("wall / thread time (min)", "CPU", "commit"),
)
POLICY_COLUMNS = (
    *("seed", "return MAE, standard VI", "return MAE, IW-VI", "RMSE standard / IW"),
    "error cut by IW (paired per task)",
    "Spearman ρ(μ, viscosity), absolute (the sign of z is arbitrary): standard / IW",
)
TABLE1_LEGEND = [
    "Discounted return (γ = 0.99) over 100 fresh real tasks per seed, deterministic policy, online",
    "belief. Cells: mean ± s.e. across seeds. Paired: joint − two-stage on the same tasks, per seed",
    "(mean ± s.e. over the tasks; joint better if the mean > 2 s.e., worse if < −2 s.e., else tie;",
    "tie (same policy) where joint returned the two-stage policy),",
    "then mean ± s.e. of the per-seed means. Oracle: mean ± s.e. over its seeds. Gap closed:",
    "(return − random) / (oracle − random). Model return MAE / bias: predicted − real return of the",
    "iteration's policy over the offline tasks. MM step: J(previous; new model) − J(previous;",
    "previous model) + J(new; new model) − J(previous; new model) = the whole iteration, then",
    "what was kept (new: the new agent; same policy: the phase returned its warm start; kept:",
    "the previous agent; policy: an older run that recorded only the policy step). Wall /",
    "thread time: the phases' sum (thread time leaves out pauses; resumed: a phase resumed from",
    "a checkpoint inside it counts only its last part). CPU: what the phases ran on. Commit:",
    "the code's commit at the run's start (results.json, provenance). —: absent.",
]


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


def fmt(mean: float, se: float | None = None, signed: bool = False) -> str:
    """``−9.43 ± 0.41`` (a real minus sign; no ``±`` without an error; ``+`` if ``signed``).

    Example:
        >>> fmt(-9.432, 0.41), fmt(0.5, math.nan, signed=True)
        ('−9.43 ± 0.41', '+0.50')
    """
    text = f"{mean:+.2f}" if signed else f"{mean:.2f}"
    text = text.replace("-", "−")
    if se is not None and math.isfinite(se):
        text += f" ± {se:.2f}"
    return text


def verdict(mean: float, stderr: float) -> str:
    """One seed's paired test of joint − two-stage: beyond two standard errors either way.

    Example:
        >>> verdict(0.5, 0.2), verdict(0.3, 0.2), verdict(-0.5, 0.2)
        ('joint better', 'tie', 'joint worse')
    """
    if mean > 2 * stderr:
        return "joint better"
    return "joint worse" if mean < -2 * stderr else "tie"


def kept_previous_policy(result: dict) -> bool:
    """Whether the run's joint policy is the one its last outer iteration started from: the MM
    step rejected the new iterate, or the planning phase kept its check at 0 transitions.

    Example:
        >>> it2 = {"mm": {"accepted": True}, "objective": {"kept": {"transitions": 0}}}
        >>> kept_previous_policy({"iterations": {"1": {}, "2": it2}})
        True
    """
    its = result.get("iterations", {})
    if len(its) < 2:
        return False
    last = its[max(its, key=int)]
    kept = last.get("objective", {}).get("kept", {})
    return last.get("mm", {}).get("accepted") is False or kept.get("transitions") == 0


def mm_cell(iteration: dict) -> str:
    """An MM step's halves and decision (``iteration`` is ``results["iterations"][k]``).

    Example:
        >>> mm = {"model_step": -1.09, "policy_step": 0.98, "iteration_step": -0.12,
        ...       "accepted": False}
        >>> mm_cell({"mm": mm})
        '−1.09 + 0.98 = −0.12: kept'
        >>> mm_cell({"mm": {"difference": 0.0, "accepted": True},
        ...          "objective": {"kept": {"transitions": 0}}})
        'policy +0.00: new model, same policy'
    """
    mm = iteration["mm"]
    if mm["accepted"]:
        same = iteration.get("objective", {}).get("kept", {}).get("transitions") == 0
        decision = "new model, same policy" if same else "new"
    else:
        decision = "kept"
    if "model_step" in mm:
        steps = (mm[k] for k in ("model_step", "policy_step", "iteration_step"))
        return "{} + {} = {}: ".format(*map(fmt, steps)) + decision
    if "difference" in mm:
        return f"policy {fmt(mm['difference'], signed=True)}: {decision}"
    return decision


def seed_verdict(result: dict) -> str:
    """:func:`verdict` of one run, or "tie (same policy)" where joint returned the two-stage
    policy: a paired difference then comes from the belief alone, however small its s.e."""
    if kept_previous_policy(result):
        return "tie (same policy)"
    return verdict(result["paired_difference"]["mean"], result["paired_difference"]["stderr"])


def _seed_dirs(root: Path) -> list[tuple[int, Path]]:
    return sorted((int(p.name[4:]), p) for p in root.glob("seed*") if p.name[4:].isdigit())


def _regimes(root: Path, also: tuple[str, ...] = ()) -> list[str]:
    """The sub-directories of ``root`` named ``shift_*`` (or in ``also``), sorted."""
    names = (p.name for p in root.iterdir() if p.is_dir()) if root.is_dir() else ()
    return sorted(n for n in names if n.startswith(SHIFT) or n in also)


def _recorded(results: Path, task: str, kind: str) -> list[tuple[int, dict]]:
    """``(seed, result)`` of every ``results/<task>/<kind>_seed<k>.json``, by seed."""
    prefix = f"{kind}_seed"
    paths = {p.stem[len(prefix) :]: p for p in (results / task).glob(f"{prefix}*.json")}
    seeds = sorted((int(seed), p) for seed, p in paths.items() if seed.isdigit())
    return [(seed, json.loads(p.read_text())) for seed, p in seeds]


def _copy_runs(src: Path, dest: Path, file: str, kind: str, done: Callable[[dict], bool]) -> None:
    """``src/seed<k>/<file>`` to ``dest/<kind>_seed<k>.json`` where ``done(result)``."""
    for seed, path in _seed_dirs(src):
        result = json.loads((path / file).read_text()) if (path / file).exists() else {}
        if result and done(result):
            dest.mkdir(parents=True, exist_ok=True)
            slim = {k: v for k, v in result.items() if k != "curves"}
            (dest / f"{kind}_seed{seed}.json").write_text(json.dumps(slim, indent=1) + "\n")


def collect(runs: Path, out_results: Path) -> None:
    """Copies every finished run under ``runs`` into ``out_results`` (see the module doc)."""
    # kind: (its file, its studies, tasks, whether a result is finished, where the runs of
    # run dirs that name no study go: preset=default runs to results/default, the oracle to
    # results/<task>, which every study without its own oracle reads)
    kinds = {
        "joint": ("results.json", _regimes(runs / "joint"), TASKS, _joint_done, DEFAULT),
        "bounds": ("bounds.json", [], TASKS, lambda r: True, ""),
        PE: ("results.json", _regimes(runs / PE, (DEFAULT,)), ("pendulum",), _predicted, DEFAULT),
    }
    for kind, (file, regimes, tasks, done, unnamed) in kinds.items():
        for study in ("", "paper", *regimes):
            for task in tasks:
                src, dest = runs / kind / study / task, out_results / (study or unnamed) / task
                _copy_runs(src, dest, file, kind, done)


def _joint_done(result: dict) -> bool:
    return "joint_return" in result


def _predicted(result: dict) -> bool:
    return "iw_vi" in result.get("prediction", {})


def oracle(results: Path, study: str, task: str) -> tuple[float, float, int] | None:
    """Mean, s.e. and number of seeds of the oracle's return on ``task``: the study's own
    ``bounds_seed<k>.json`` files, else those of ``results/<task>/``; ``None`` without any.

    Example:
        >>> oracle(Path("/nonexistent"), "paper", "pendulum") is None
        True
    """
    for root in dict.fromkeys((results / study, results)):
        values = [b["oracle"]["mean"] for _, b in _recorded(root, task, "bounds") if "oracle" in b]
        if values:
            return (*mean_se(values), len(values))
    return None


def _header(columns: tuple[str, ...]) -> list[str]:
    return ["| " + " | ".join(columns) + " |", "|---" * len(columns) + "|"]


def _not_run(where: Path) -> str:
    return f"Not run yet (no `{Path('results', where).as_posix()}`)."


def _per_iteration(its: dict, key: str, show: Callable, skip_first: bool = False) -> str:
    """``show(its[k][a][b])`` for ``key = "a/b"`` per iteration ``k``, joined by `` / ``;
    ``—`` where absent, and for the whole cell where every iteration lacks it."""
    cells = []
    for k in sorted(its, key=int)[1 if skip_first else 0 :]:
        value = its[k]
        for part in key.split("/"):
            value = value.get(part) if isinstance(value, dict) else None
        cells.append(value)
    if all(c is None for c in cells):
        return "—"
    return " / ".join("—" if c is None else show(c) for c in cells)


def _time_cell(r: dict) -> str:
    """Wall and thread minutes of the phases; ``resumed`` where a phase was resumed from a
    checkpoint inside it (its time then counts only the last part, and wall time counts any
    pause of the process)."""
    thread = r.get("total_cpu_seconds")
    cell = f"{r['total_seconds'] / 60:.1f} / " + ("—" if thread is None else f"{thread / 60:.1f}")
    resumed = any("resumed_at" in phase for phase in r.get("phases", {}).values())
    return cell + (" (resumed)" if resumed else "")


def _machine_cell(r: dict) -> str:
    """The CPU models the phases ran on, with "native bf16" or "no native bf16"; — if the
    run predates the record.

    Example:
        >>> machine = {"cpu": "AMD EPYC", "native_bf16": False}
        >>> _machine_cell({"phases": {"a": {"machine": machine}, "b": {}}})
        'AMD EPYC (no native bf16)'
    """
    machines = [p["machine"] for p in r.get("phases", {}).values() if "machine" in p]
    names = dict.fromkeys(
        f"{m['cpu']} ({'native' if m['native_bf16'] else 'no native'} bf16)" for m in machines
    )
    return "; ".join(names) or "—"


def _seed_row(task: str, seed: int, r: dict) -> str:
    its, p = r["iterations"], r["paired_difference"]
    mae = _per_iteration(its, "return_error/return_mae", fmt)
    bias = _per_iteration(its, "return_error/return_bias", lambda v: fmt(v, signed=True))
    kappas = " / ".join(f"{its[k]['kappa']:.2e}" for k in ("1", "2") if k in its)
    mm = "; ".join(mm_cell(its[k]) for k in sorted(its, key=int)[1:] if "mm" in its[k]) or "—"
    return (
        f"| {task} | {seed} | {fmt(r['two_stage_return'])} | {fmt(r['joint_return'])} | "
        f"{fmt(p['mean'], p['stderr'], signed=True)} | {seed_verdict(r)} | "
        f"{mae} | {bias} | {mm} | {kappas} | {_time_cell(r)} | {_machine_cell(r)} | "
        f"{commit_cell(r)} |"
    )


def commit_cell(result: dict) -> str:
    """The commit the run started at (``+dirty`` if tracked files differed from it; ``,
    resumed at`` the later commits), or — for a run that predates the record.

    Example:
        >>> commit_cell({"provenance": {"commit": "0123456789ab", "dirty": True,
        ...     "resumes": [{"commit": "fedcba987654", "dirty": False}]}})
        '0123456+dirty, resumed at fedcba9'
        >>> commit_cell({})
        '—'
    """
    provenance = result.get("provenance")
    if not provenance or provenance.get("commit") is None:
        return "—"

    def short(start: dict) -> str:
        return start["commit"][:7] + ("+dirty" if start.get("dirty") else "")

    later = dict.fromkeys(
        short(r) for r in provenance.get("resumes", []) if r.get("commit") is not None
    )
    later.pop(short(provenance), None)
    return short(provenance) + (f", resumed at {', '.join(later)}" if later else "")


def _counts(rows: list[tuple[int, dict]]) -> tuple[int, int, int]:
    """Seeds where joint is better, ties and is worse."""
    verdicts = [seed_verdict(r) for _, r in rows]
    better, worse = verdicts.count("joint better"), verdicts.count("joint worse")
    return better, len(verdicts) - better - worse, worse


def _seeds(n: int) -> str:
    return f"{n} seed{'s' if n > 1 else ''}"


def _summary_row(task: str, rows: list[tuple[int, dict]], bound, paper: bool) -> str:
    two = mean_se([r["two_stage_return"] for _, r in rows])
    joint = mean_se([r["joint_return"] for _, r in rows])
    paired = mean_se([r["paired_difference"]["mean"] for _, r in rows])
    random_ = [r["bounds"]["random"]["mean"] for _, r in rows if "random" in r["bounds"]]
    r_mean = mean_se(random_)[0] if random_ else math.nan
    gap, oracle_cell = "—", "—"
    if bound is not None:
        o_mean, o_se, n = bound
        oracle_cell = f"{fmt(o_mean, o_se)} ({_seeds(n)})"
        if random_:
            span = o_mean - r_mean
            gap = f"{fmt((two[0] - r_mean) / span)} / {fmt((joint[0] - r_mean) / span)}"
    row = (
        f"| {task} | {len(rows)} | {fmt(r_mean)} | {fmt(*two)} | **{fmt(*joint)}** | "
        f"{fmt(*paired, signed=True)} | {' / '.join(map(str, _counts(rows)))} | "
        f"{oracle_cell} | {gap} |"
    )
    return row + (f" {' / '.join(fmt(v) for v in PAPER[task])} |" if paper else "")


def verdict_line(task: str, rows: list[tuple[int, dict]]) -> str:
    """The plain-facts sentence of one task's paired tests.

    Example:
        >>> run = lambda m, s: {"paired_difference": {"mean": m, "stderr": s}}
        >>> verdict_line("pendulum", [(0, run(1.0, 0.1)), (1, run(0.0, 0.1))])
        'pendulum: joint better on 1 of 2 seeds, tie on 1, worse on 0; mean paired +0.50 ± 0.50.'
    """
    better, tie, worse = _counts(rows)
    paired = mean_se([r["paired_difference"]["mean"] for _, r in rows])
    return (
        f"{task}: joint better on {better} of {_seeds(len(rows))}, "
        f"tie on {tie}, worse on {worse}; mean paired {fmt(*paired, signed=True)}."
    )


def joint_table(
    results: Path,
    study: str,
    heading: str,
    paper: bool = False,
    note: str | None = None,
    tasks: tuple[str, ...] = TASKS,
) -> list[str]:
    """One Table-1-like study (``results/<study>/<task>/joint_seed<k>.json``) over ``tasks``:
    its summary table (the paper's numbers beside it if ``paper``; ``note`` above it), one
    verdict sentence per task and the per-seed table; a task without runs reads "not run yet"."""
    found = {task: _recorded(results / study, task, "joint") for task in tasks}
    lines = ["", heading, "", *([f"{note}.", ""] if note else [])]
    if not any(found.values()):
        return [*lines, _not_run(Path(study, "<task>", "joint_seed<k>.json"))]
    summary = SUMMARY_COLUMNS + (("paper two-stage / joint",) if paper else ())
    lines += _header(summary)
    per_seed, verdicts = ["", "Per seed:", "", *_header(SEED_COLUMNS)], [""]
    for task, rows in found.items():
        if not rows:
            lines.append(f"| {task} | 0 | | not run yet |" + " |" * (len(summary) - 4))
            continue
        lines.append(_summary_row(task, rows, oracle(results, study, task), paper))
        verdicts.append(f"- {verdict_line(task, rows)}")
        per_seed += [_seed_row(task, seed, r) for seed, r in rows]
    iterations = iteration_table(results, study, found)
    return lines + verdicts + per_seed + iterations


ITERATION_COLUMNS = (
    *("task", "seed", "iteration", "real return", "paired − two-stage", "gap closed"),
    *("MM step: model + policy = iteration", "model return MAE", "minutes"),
)


def iteration_minutes(result: dict, k: str) -> float:
    """Wall minutes of the phases of outer iteration ``k`` (``it<k>/...``)."""
    phases = result.get("phases", {})
    return sum(v.get("seconds", 0.0) for n, v in phases.items() if n.startswith(f"it{k}/")) / 60


def iteration_table(
    results: Path, study: str, found: dict[str, list[tuple[int, dict]]]
) -> list[str]:
    """One row per evaluated outer iteration of the runs that planned more than two (none
    without such runs): its real return, paired difference to two-stage and gap closed,
    its MM step and model return error, and what the iteration cost."""
    long = {
        task: [(seed, r) for seed, r in rows if len(r["iterations"]) > 2 or "stopped" in r]
        for task, rows in found.items()
    }
    if not any(long.values()):
        return []
    lines = ["", "Per outer iteration (runs with `joint.outer_iterations` > 2):", ""]
    lines += _header(ITERATION_COLUMNS)
    for task, rows in long.items():
        bound = oracle(results, study, task)
        for seed, r in rows:
            random_ = r.get("bounds", {}).get("random", {}).get("mean")
            for k in sorted(r["iterations"], key=int):
                it = r["iterations"][k]
                if "eval" not in it:
                    continue
                real = it["eval"]["mean"]
                paired = it.get("paired_difference")
                gap = "—"
                if bound is not None and random_ is not None:
                    gap = fmt((real - random_) / (bound[0] - random_))
                error = it.get("return_error", {}).get("return_mae")
                lines.append(
                    f"| {task} | {seed} | {k} | {fmt(real)} | "
                    f"{'—' if paired is None else fmt(paired['mean'], paired['stderr'], True)} | "
                    f"{gap} | {mm_cell(it) if 'mm' in it else '—'} | "
                    f"{'—' if error is None else fmt(error)} | {iteration_minutes(r, k):.1f} |"
                )
            if "stopped" in r:
                lines.append(
                    f"| {task} | {seed} | stop | joint.stop=kept after iteration "
                    f"{r['stopped']['after_iteration']} of {r['stopped']['planned_iterations']}"
                    " |" + " |" * (len(ITERATION_COLUMNS) - 4)
                )
    return lines


def joint_studies(results: Path) -> list[str]:
    """Table 1 at both presets, then one table per covariate-shift regime."""
    lines = ["## Table 1 (generated)", "", *TABLE1_LEGEND]
    lines += joint_table(results, DEFAULT, "### Table 1, preset=default", paper=True)
    lines += joint_table(results, "paper", "### Table 1, preset=paper", paper=True)
    if any(_recorded(results / SUPERSEDED, t, "joint") for t in TASKS):
        heading = "### Table 1, preset=default before the monotone MM loop (superseded)"
        lines += joint_table(results, SUPERSEDED, heading, paper=True, note=SUPERSEDED_NOTE)
    lines += ["", "## Covariate shift (generated)", ""]
    lines.append("Layout as in Table 1; only the offline data differ from preset=default.")
    regimes = {
        regime: tasks
        for regime in _regimes(results)
        if (tasks := tuple(t for t in TASKS if _recorded(results / regime, t, "joint")))
    }
    for regime, tasks in regimes.items():
        heading = f"### Covariate shift, regime `{regime}`"
        lines += joint_table(results, regime, heading, tasks=tasks)
    return (
        lines
        if regimes
        else [*lines, "", _not_run(Path(f"{SHIFT}*", "<task>", "joint_seed<k>.json"))]
    )


def _spearman_cell(result: dict) -> str:
    spearman = result.get("encoder_spearman", {})
    fits = sorted(spearman, key=lambda name: ("iw" in name, name))
    if not fits:  # no encoder correlations recorded
        return "—"
    first, last = (abs(spearman[f]["z0_vs_viscosity"]) for f in (fits[0], fits[-1]))
    return f"{first:.2f} / {last:.2f}"


def error_cut(prediction: dict) -> tuple[float, float] | None:
    """Mean and s.e. over the tasks of ``|error of standard VI| − |error of IW-VI|`` (the same
    real return per task), from the per-task returns; ``None`` where they are not recorded.

    Example:
        >>> fit = lambda predicted: {"real_return": [0.0, 0.0], "predicted_return": predicted}
        >>> error_cut({"standard_vi": fit([3.0, -2.0]), "iw_vi": fit([1.0, -1.0])})
        (1.5, 0.5)
    """
    standard, iw = prediction["standard_vi"], prediction["iw_vi"]
    if "predicted_return" not in standard or "predicted_return" not in iw:
        return None
    cuts = [
        abs(ps - rs) - abs(pi - ri)
        for ps, rs, pi, ri in zip(
            standard["predicted_return"],
            standard["real_return"],
            iw["predicted_return"],
            iw["real_return"],
            strict=True,
        )
    ]
    return mean_se(cuts)


def _error_cut_cell(prediction: dict) -> str:
    cut = error_cut(prediction)
    if cut is None:
        return "—"
    mean, se = cut
    return f"{fmt(mean, se, signed=True)} ({verdict(mean, se).replace('joint', 'IW')})"


def policy_table(results: Path, study: str) -> list[str]:
    """The policy-evaluation seeds of one study (``results/<study>/pendulum/``)."""
    titles = {
        DEFAULT: "preset=default",
        "paper": "preset=paper",
        SUPERSEDED: "preset=default before the monotone MM loop (superseded)",
    }
    title = titles.get(study, f"regime `{study}`")
    lines = ["", f"### Policy evaluation, {title}", ""]
    if study == SUPERSEDED:
        lines += [f"{SUPERSEDED_NOTE}.", ""]
    found = _recorded(results / study, "pendulum", PE)
    if not found:
        return [*lines, _not_run(Path(study, "pendulum", f"{PE}_seed<k>.json"))]
    lines += _header(POLICY_COLUMNS)
    for seed, result in found:
        pred = result["prediction"]
        lines.append(
            f"| {seed} | {pred['standard_vi']['return_mae']:.2f} | {pred['iw_vi']['return_mae']:.2f} "
            f"| {pred['standard_vi']['return_rmse']:.2f} / {pred['iw_vi']['return_rmse']:.2f} "
            f"| {_error_cut_cell(pred)} | {_spearman_cell(result)} |"
        )
    standard, iw = (
        fmt(*mean_se([r["prediction"][label]["return_mae"] for _, r in found]))
        for label in ("standard_vi", "iw_vi")
    )
    return [*lines, f"| **mean ± s.e.** | **{standard}** | **{iw}** | | | |"]


def policy_evaluation(results: Path) -> list[str]:
    """Policy evaluation at both presets, then per regime run, then the superseded runs."""
    lines = ["", "## Policy evaluation (generated)", ""]
    lines += [
        "Target policy: swing-up with a PD catch designed for zero viscosity, from (π, 0), in",
        "each of the 100 offline tasks. Return error: |predicted − real| discounted return per",
        "task (prediction = mean of 8 model samples with z = μ_m), averaged over the 100 tasks.",
    ]
    regimes = [s for s in _regimes(results) if _recorded(results / s, "pendulum", PE)]
    superseded = [SUPERSEDED] if _recorded(results / SUPERSEDED, "pendulum", PE) else []
    for study in (DEFAULT, "paper", *regimes, *superseded):
        lines += policy_table(results, study)
    return lines


FIGURE_SOURCES = "sources.json"
"""In the figures folder: the seed each copied figure came from (``{docs name: seed}``), so
that a report made from a runs folder without that seed does not replace it."""


def copy_figures(runs: list[Path], dest: Path, recorded: tuple[str, ...] = ()) -> list[str]:
    """Copies each paper figure from the lowest-numbered finished seed that has it, over all
    the runs folders in ``runs`` (a run still going has figures of its first phases but no
    ``results.json``), unless an earlier report copied it from a lower seed (``sources.json``
    in ``dest``); the figures of the regimes in ``recorded`` (studies whose runs live in
    another runs folder) stay listed."""
    lines = ["", "## Figures (generated)", ""]
    dest.mkdir(parents=True, exist_ok=True)
    sources_file = dest / FIGURE_SOURCES
    sources = json.loads(sources_file.read_text()) if sources_file.exists() else {}
    found_regimes = {r for root in runs for kind in ("joint", PE) for r in _regimes(root / kind)}
    for (kind, task, name), target in figures_of(
        ("paper", *sorted({*found_regimes, *recorded}))
    ).items():
        # the lowest finished seed (with a results.json) that has the figure
        found = sorted(
            (seed, path / "figures" / name)
            for root in runs
            for seed, path in _seed_dirs(root / kind / task)
            if (path / "results.json").exists() and (path / "figures" / name).exists()
        )
        earlier = sources.get(target) if (dest / target).exists() else None
        if found and (earlier is None or found[0][0] <= earlier):
            seed, source = found[0]
            shutil.copyfile(source, dest / target)
            sources[target] = seed
            lines.append(f"- [{target}](figures/{target}) ({kind}, {task}, seed {seed}: `{name}`)")
        elif (dest / target).exists():
            from_seed = "" if earlier is None else f", seed {earlier}"
            lines.append(
                f"- [{target}](figures/{target}) ({kind}, {task}{from_seed}: an earlier report's)"
            )
    sources_file.write_text(json.dumps(dict(sorted(sources.items())), indent=1) + "\n")
    return lines


OVER_PREDICTED = 5.0
"""A task whose two-stage return the plain model predicts this much above the real one."""
RETURN_ERROR_FIGURE = "two_stage_return_error.png"


def return_error_panel(
    study: str, task: str, rows: list[tuple[int, dict]]
) -> tuple[str, dict[str, tuple[list[float], list[float]]]] | None:
    """``(title, {seed label: (real, predicted)})`` of iteration 1 (the plain model and the
    two-stage policy) over the seeds that recorded it; ``None`` if none did."""
    series = {
        f"seed {seed}": (error["real_return"], error["predicted_return"])
        for seed, r in rows
        if (error := r.get("iterations", {}).get("1", {}).get("return_error"))
    }
    if not series:
        return None
    gaps = [
        predicted - real
        for reals, predictions in series.values()
        for real, predicted in zip(reals, predictions, strict=True)
    ]
    over = sum(gap > OVER_PREDICTED for gap in gaps)
    mae = sum(abs(gap) for gap in gaps) / len(gaps)
    name = {DEFAULT: "preset=default", "paper": "preset=paper"}.get(study, study)
    title = f"{name}, {task}: MAE {mae:.2f}\n{over} of {len(gaps)} over-predicted by > {OVER_PREDICTED:g}"
    return title, series


def return_error_figure(results: Path, dest: Path) -> list[str]:
    """The plain model's predicted against real return of the two-stage policy per offline
    task (``iterations/1/return_error`` of ``results/<study>/<task>/joint_seed<k>.json``), one
    row of panels per task and one panel per study, as ``dest/two_stage_return_error.png``;
    its line for the figure list (none without such records)."""
    studies = (DEFAULT, "paper", *_regimes(results))
    rows = []
    for task in TASKS:
        panels = [
            return_error_panel(s, task, _recorded(results / s, task, "joint")) for s in studies
        ]
        if panels := [panel for panel in panels if panel is not None]:
            rows.append(panels)
    if not rows:
        return []
    plot_return_error_grid(rows, dest / RETURN_ERROR_FIGURE)
    return [
        f"- [{RETURN_ERROR_FIGURE}](figures/{RETURN_ERROR_FIGURE}) (joint, every study and task"
        " with the record: the plain model's predicted against real return of the two-stage"
        " policy per offline task, one colour per seed)"
    ]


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
    parser.add_argument(
        "--runs", type=Path, nargs="+", default=[REPO / "runs"], help="one or more runs folders"
    )
    parser.add_argument("--results", type=Path, default=REPO / "results")
    parser.add_argument("--doc", type=Path, default=REPO / "docs" / "results.md")
    args = parser.parse_args(argv)
    for runs in args.runs:
        if not runs.is_dir():
            raise SystemExit(f"--runs {runs}: not a directory")
    for runs in args.runs:
        collect(runs, args.results)
    lines = joint_studies(args.results)
    lines += policy_evaluation(args.results)
    recorded = tuple(_regimes(args.results))
    lines += copy_figures(args.runs, args.doc.parent / "figures", recorded)
    lines += return_error_figure(args.results, args.doc.parent / "figures")
    write_section(args.doc, lines)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
