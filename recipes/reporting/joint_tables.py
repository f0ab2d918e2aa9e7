"""The Table-1-like tables of the joint runs: the summary per task, the per-seed rows and
the per-iteration rows of runs with more than two outer iterations, computed from the
per-task returns of ``results/<study>/<task>/joint_seed<k>.json``."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

from reporting.layout import PAPER, TASKS, oracle, paper_family, recorded_runs
from reporting.numbers import (
    fmt,
    joint_return,
    mean_return,
    mean_se,
    paired,
    two_stage_return,
    verdict,
)

__all__ = [
    "ITERATION_COLUMNS",
    "SEED_COLUMNS",
    "SUMMARY_COLUMNS",
    "TABLE1_LEGEND",
    "commit_cell",
    "header",
    "iteration_minutes",
    "iteration_table",
    "joint_table",
    "kept_previous_policy",
    "mm_cell",
    "not_run",
    "seed_row",
    "seed_verdict",
    "verdict_line",
]


SUMMARY_COLUMNS = (
    *("task", "seeds", "random", "two-stage", "joint", "paired joint − two-stage"),
    *("joint better / tie / worse", "oracle (seeds)", "gap closed: two-stage / joint"),
)

SEED_COLUMNS = (
    *("task", "seed", "two-stage", "joint", "paired", "verdict", "model return MAE it1 / it2"),
    *("model return bias it1 / it2", "MM step: model + policy = iteration", "κ̃ it1 / it2"),
    *("wall / thread time (min)", "CPU", "commit"),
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
    return verdict(*paired(result))


def header(columns: tuple[str, ...]) -> list[str]:
    return ["| " + " | ".join(columns) + " |", "|---" * len(columns) + "|"]


def not_run(where: Path) -> str:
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


def seed_row(task: str, seed: int, r: dict) -> str:
    its, p = r["iterations"], paired(r)
    mae = _per_iteration(its, "return_error/return_mae", fmt)
    bias = _per_iteration(its, "return_error/return_bias", lambda v: fmt(v, signed=True))
    kappas = " / ".join(f"{its[k]['kappa']:.2e}" for k in ("1", "2") if k in its)
    mm = "; ".join(mm_cell(its[k]) for k in sorted(its, key=int)[1:] if "mm" in its[k]) or "—"
    return (
        f"| {task} | {seed} | {fmt(two_stage_return(r))} | {fmt(joint_return(r))} | "
        f"{fmt(*p, signed=True)} | {seed_verdict(r)} | "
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
    two = mean_se([two_stage_return(r) for _, r in rows])
    joint = mean_se([joint_return(r) for _, r in rows])
    pairs = mean_se([paired(r)[0] for _, r in rows])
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
        f"{fmt(*pairs, signed=True)} | {' / '.join(map(str, _counts(rows)))} | "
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
    pairs = mean_se([paired(r)[0] for _, r in rows])
    return (
        f"{task}: joint better on {better} of {_seeds(len(rows))}, "
        f"tie on {tie}, worse on {worse}; mean paired {fmt(*pairs, signed=True)}."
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
    found = {task: recorded_runs(results / study, task, "joint") for task in tasks}
    lines = ["", heading, "", *([f"{note}.", ""] if note else [])]
    if not any(found.values()):
        return [*lines, not_run(Path(study, "<task>", "joint_seed<k>.json"))]
    summary = SUMMARY_COLUMNS + (("paper two-stage / joint",) if paper else ())
    lines += header(summary)
    per_seed, verdicts = ["", "Per seed:", "", *header(SEED_COLUMNS)], [""]
    for task, rows in found.items():
        if not rows:
            lines.append(f"| {task} | 0 | | not run yet |" + " |" * (len(summary) - 4))
            continue
        bound = oracle(results, study, task, shared=paper_family(task, rows))
        lines.append(_summary_row(task, rows, bound, paper))
        verdicts.append(f"- {verdict_line(task, rows)}")
        per_seed += [seed_row(task, seed, r) for seed, r in rows]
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
    lines += header(ITERATION_COLUMNS)
    for task, rows in long.items():
        bound = oracle(results, study, task, shared=paper_family(task, rows))
        for seed, r in rows:
            random_ = r.get("bounds", {}).get("random", {}).get("mean")
            for k in sorted(r["iterations"], key=int):
                it = r["iterations"][k]
                if "eval" not in it:
                    continue
                real = mean_return(r, k)
                pair = paired(r, k) if k != "1" else None
                gap = "—"
                if bound is not None and random_ is not None:
                    gap = fmt((real - random_) / (bound[0] - random_))
                error = it.get("return_error", {}).get("return_mae")
                lines.append(
                    f"| {task} | {seed} | {k} | {fmt(real)} | "
                    f"{'—' if pair is None else fmt(*pair, True)} | "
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
