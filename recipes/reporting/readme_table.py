"""The README's short results table: four rows, each a study and task, with the random
policy, two-stage, joint, the best peer and the oracle, mean over the recorded seeds."""

from __future__ import annotations

from pathlib import Path

from reporting.joint_tables import seed_verdict
from reporting.layout import oracle, paper_family, recorded_runs
from reporting.numbers import fmt, joint_return, mean_se, two_stage_return
from reporting.peer_tables import PEER_PREFIX, peer_names

__all__ = ["README_ROWS", "readme_table"]

README_ROWS = (
    ("paper", "pendulum", "Table 1, `preset=paper`", "results/table1.md#table-1-presetpaper"),
    ("paper", "cartpole", "Table 1, `preset=paper`", "results/table1.md#table-1-presetpaper"),
    ("default", "halfcheetah", "HalfCheetah, `preset=default`", "results/halfcheetah.md"),
    ("default", "pendulum", "Table 1, `preset=default`", "results/table1.md#table-1-presetdefault"),
)
"""(study, task, label, the docs page and anchor with the full tables)."""


def _best_peer(results: Path, study: str, task: str) -> str:
    """The peer with the highest mean last-evaluation return, e.g. ``+54.23 (td3bc-none)``."""
    best = None
    for name in peer_names(results, study, task):
        values = [
            sum(r["last"]["per_task"]) / len(r["last"]["per_task"])
            for _, r in recorded_runs(results / study, task, name)
        ]
        mean = sum(values) / len(values)
        if best is None or mean > best[0]:
            best = (mean, name[len(PEER_PREFIX) :])
    return "—" if best is None else f"{fmt(best[0])} (`{best[1]}`)"


def readme_table(results: Path, docs: str = "docs/") -> list[str]:
    """The table's lines (a row only where the study has recorded runs of the task)."""
    columns = [
        "study",
        "task",
        "seeds",
        "random",
        "two-stage",
        "joint",
        "joint better / tie / worse",
    ]
    columns += ["best peer", "oracle"]
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for study, task, label, page in README_ROWS:
        runs = recorded_runs(results / study, task, "joint")
        if not runs:
            continue
        randoms = [r["bounds"]["random"]["mean"] for _, r in runs]
        words = [seed_verdict(r).split(" (")[0] for _, r in runs]  # "tie (same policy)": a tie
        tally = " / ".join(str(words.count(w)) for w in ("joint better", "tie", "joint worse"))
        top = oracle(results, study, task, shared=paper_family(task, runs))
        cells = [
            f"[{label}]({docs}{page})",
            task,
            str(len(runs)),
            fmt(mean_se(randoms)[0]),
            fmt(*mean_se([two_stage_return(r) for _, r in runs])),
            fmt(*mean_se([joint_return(r) for _, r in runs])),
            tally,
            _best_peer(results, study, task),
            "—" if top is None else fmt(top[0]),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines
