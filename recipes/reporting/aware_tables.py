"""The runs of a model that knows where it is wrong (docs/concepts.md): each run of a
``results/aware_*/<task>/`` study beside the ``preset=default`` run and the best peer of the
same seed (the same data and evaluation tasks), with the in-model J of each iteration against
its real return."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

from reporting.joint_tables import commit_cell, header, iteration_minutes, mm_cell
from reporting.layout import DEFAULT
from reporting.numbers import (
    fmt,
    joint_return,
    mean_se,
    paired,
    task_returns,
    two_stage_return,
    verdict,
)
from reporting.peer_tables import paired_cell
from reporting.study_tables import gap_closed, run_label, seed_oracle, study_rows

__all__ = [
    *("AWARE", "AWARE_COLUMNS", "SUMMARY_COLUMNS", "aware_summary", "aware_table"),
    *("best_peer", "bound_cell", "iteration_bound", "lost_acceptances"),
]

AWARE = "aware_"
"""Studies of the model-aware options: ``results/aware_*/<task>/``."""

AWARE_COLUMNS = (
    *("run", "seed", "two-stage", "joint", "paired joint − two-stage"),
    *("best peer (last eval.)", "paired joint − peer", "gap closed: joint"),
    *("J / real return per iteration", "MM step: model + policy = iteration", "minutes"),
    "commit",
)


SUMMARY_COLUMNS = (
    *("run", "seeds", "two-stage, mean", "joint, mean", "joint − best peer, mean of the seeds"),
    *("J ≤ real + 2 s.e. (iterations)", "accepted MM steps that lost (paired < −1 s.e.)"),
)


def lost_acceptances(result: dict) -> tuple[int, int]:
    """``(lost, accepted)``: the MM steps the run accepted, and how many of them lowered the
    real return against the iteration before by more than one standard error (paired over the
    evaluation tasks).

    Example:
        >>> its = {"1": {"eval": {"per_task": [1.0, 2.0, 3.0]}},
        ...        "2": {"mm": {"accepted": True}, "eval": {"per_task": [0.0, 1.0, 1.0]}}}
        >>> lost_acceptances({"iterations": its})
        (1, 1)
    """
    lost = accepted = 0
    its = sorted(result["iterations"], key=int)
    for before, k in itertools.pairwise(its):
        if result["iterations"][k].get("mm", {}).get("accepted"):
            accepted += 1
            pairs = zip(task_returns(result, before), task_returns(result, k), strict=True)
            mean, se = mean_se([after - first for first, after in pairs])
            lost += mean < -se
    return lost, accepted


def aware_summary(results: Path, task: str) -> list[str]:
    """One row per run label of :func:`aware_table` over the seeds it has: the mean returns,
    the mean paired distance to each seed's best peer, how many iterations' J is a bound and
    how many accepted MM steps lost in the real family."""
    rows = study_rows(results, task, AWARE)
    if not rows:
        return []
    groups: dict[str, list[tuple[int, dict]]] = {}
    for study, seed, r in rows:
        groups.setdefault(run_label(r, study), []).append((seed, r))
    lines = header(SUMMARY_COLUMNS)
    for label, runs in groups.items():
        n = len(runs)
        two = sum(two_stage_return(r) for _, r in runs) / n
        joint = sum(joint_return(r) for _, r in runs) / n
        to_peer = []
        for seed, r in runs:
            peer = best_peer(results, DEFAULT, task, seed)
            if peer is not None:
                to_peer.append(paired_cell(r, peer[1])[0])
        peer_cell = fmt(sum(to_peer) / len(to_peer), signed=True) if to_peer else "—"
        bounds = [iteration_bound(r["iterations"][k]) for _, r in runs for k in r["iterations"]]
        bounds = [b for b in bounds if b is not None]
        held = sum(b["holds"] for b in bounds)
        lost = [lost_acceptances(r) for _, r in runs]
        seeds = ", ".join(str(seed) for seed, _ in runs)
        lines.append(
            f"| {label} | {seeds} | {fmt(two, signed=True)} | {fmt(joint, signed=True)} | "
            f"{peer_cell} | {held} of {len(bounds)} | "
            f"{sum(x for x, _ in lost)} of {sum(y for _, y in lost)} |"
        )
    return lines


def best_peer(results: Path, study: str, task: str, seed: int) -> tuple[str, list[float]] | None:
    """The peer of ``study``'s ``seed`` with the highest mean return at its last evaluation,
    and its per-task returns (``None`` without peers).

    Example:
        >>> best_peer(Path("/nonexistent"), "default", "halfcheetah", 0) is None
        True
    """
    found = []
    for path in sorted((results / study / task).glob(f"peer-*_seed{seed}.json")):
        peer = json.loads(path.read_text())
        per_task = peer["last"]["per_task"]
        name = path.stem.rsplit("_seed", 1)[0][len("peer-") :]
        found.append((sum(per_task) / len(per_task), name, per_task))
    if not found:
        return None
    _, name, per_task = max(found)
    return name, per_task


def iteration_bound(iteration: dict) -> dict | None:
    """An iteration's J beside its real return: its recorded ``bound``, else (runs made
    before it was recorded) its kept check's J against its evaluation.

    Example:
        >>> it = {"objective": {"kept": {"mean": 5.0, "stderr": 1.0}},
        ...       "eval": {"mean": 4.0, "stderr": 1.0}}
        >>> iteration_bound(it)["holds"]
        True
    """
    if "bound" in iteration:
        return iteration["bound"]
    kept, real = iteration.get("objective", {}).get("kept"), iteration.get("eval")
    if kept is None or real is None:
        return None
    margin = 2 * math.hypot(kept["stderr"], real["stderr"])
    return {
        "objective": kept["mean"],
        "real": real["mean"],
        "holds": kept["mean"] <= real["mean"] + margin,
    }


def bound_cell(result: dict) -> str:
    """``J / real`` of each evaluated iteration, ``J ≤ real + 2 s.e.`` marked ✓ (else ✗).

    Example:
        >>> its = {"1": {"bound": {"objective": 50.0, "real": 10.0, "holds": False}}}
        >>> bound_cell({"iterations": its})
        '50.00 / 10.00 ✗'
    """
    cells = []
    for k in sorted(result["iterations"], key=int):
        bound = iteration_bound(result["iterations"][k])
        if bound is not None:
            mark = "✓" if bound["holds"] else "✗"
            cells.append(f"{fmt(bound['objective'])} / {fmt(bound['real'])} {mark}")
    return "; ".join(cells) or "—"


def aware_table(results: Path, task: str) -> list[str]:
    """One row per run of every ``results/aware_*/<task>/`` study, after the
    ``preset=default`` runs of the same seeds; the best peer is that seed's, from the
    ``preset=default`` study (the same offline data and evaluation tasks)."""
    rows = study_rows(results, task, AWARE)
    if not rows:
        return []
    lines = header(AWARE_COLUMNS)
    for study, seed, r in rows:
        its = sorted(r["iterations"], key=int)
        mm = "; ".join(mm_cell(r["iterations"][k]) for k in its[1:] if "mm" in r["iterations"][k])
        mean, se = paired(r)
        peer = best_peer(results, DEFAULT, task, seed)
        peer_cells = "— | —"
        if peer is not None:
            name, per_task = peer
            diff, diff_se = paired_cell(r, per_task)
            peer_cells = (
                f"{fmt(sum(per_task) / len(per_task), signed=True)} (`{name}`) | "
                f"{fmt(diff, diff_se, signed=True)} ({verdict(diff, diff_se)})"
            )
        found = seed_oracle(results, study, task, seed, r)
        gap = (
            "—"
            if found is None
            else fmt(gap_closed(results, study, task, r, joint_return(r), seed))
        )
        minutes = sum(iteration_minutes(r, k) for k in its)
        lines.append(
            f"| {run_label(r, study)} | {seed} | {fmt(two_stage_return(r), signed=True)} | "
            f"{fmt(joint_return(r), signed=True)} | {fmt(mean, se, signed=True)} "
            f"({verdict(mean, se)}) | {peer_cells} | {gap} | {bound_cell(r)} | {mm or '—'} | "
            f"{minutes:.1f} | {commit_cell(r)} |"
        )
    return lines
