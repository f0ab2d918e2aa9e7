"""The results pages: which generated blocks each page of ``docs/results/`` holds (between
``<!-- generated:begin NAME -->`` and ``<!-- generated:end NAME -->``), the front page's
at-a-glance table and plots, and the archive of ``results/archive/``.

Which page a study's runs go to follows from the runs themselves: a MuJoCo task to its own
page; a run of one outer iteration (the plain model) or of more than two to the MM page;
``shift_*`` studies to covariate shift; the presets' to Table 1."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from reporting.aware_tables import AWARE, aware_summary, aware_table
from reporting.figures import RETURN_ERROR_FIGURE, figures_of
from reporting.joint_tables import TABLE1_LEGEND, header, joint_table, seed_verdict
from reporting.layout import (
    ABLATION,
    ARCHIVE,
    DEFAULT,
    MUJOCO_TASKS,
    ORACLE,
    PE,
    SHIFT,
    TASKS,
    archived_studies,
    recorded_runs,
    shift_regimes,
    studies_named,
)
from reporting.model_study_tables import SCALING_STUDY, scaling_table
from reporting.numbers import fmt, joint_return, mean_se, paired, two_stage_return
from reporting.peer_tables import PEER_PREFIX, peer_names, peer_studies
from reporting.plots import GAP_FIGURE, PLANNING_FIGURE, gap_bars, planning_curves
from reporting.policy_tables import POLICY_LEGEND, policy_table
from reporting.study_tables import (
    PENALTY_CHECK,
    ablation_table,
    budget_table,
    gap_closed,
    iterations_of,
    mm_table,
    penalty_tables,
)

__all__ = [
    "PAGES",
    "Page",
    "at_a_glance",
    "current_studies",
    "page_of",
    "studies_on",
]

NOT_STUDIES = (ARCHIVE, ORACLE, PENALTY_CHECK, SCALING_STUDY)


@dataclass(frozen=True)
class Context:
    results: Path
    figures: Path
    """docs/figures/, where the report draws and copies figures."""


@dataclass(frozen=True)
class Page:
    title: str
    blocks: dict[str, Callable[[Context], list[str]]]


def current_studies(results: Path) -> list[str]:
    """Every study folder of ``results/`` but the archive, the oracle and the checks: the
    presets' first, then the others by name."""
    found = [s for s in studies_named(results, "") if s not in NOT_STUDIES]
    return sorted(found, key=lambda s: (s not in (DEFAULT, "paper"), s != DEFAULT, s))


def page_of(study: str, task: str, runs: list[tuple[int, dict]]) -> str:
    """The page a study's runs of ``task`` are reported on (see the module doc)."""
    if task in MUJOCO_TASKS:
        return "halfcheetah.md"
    if runs and (
        min(iterations_of(r) for _, r in runs) == 1 or max(iterations_of(r) for _, r in runs) > 2
    ):
        return "mm-test.md"
    return "covariate-shift.md" if study.startswith(SHIFT) else "table1.md"


def studies_on(
    results: Path, page: str, tasks: tuple[str, ...] = TASKS
) -> list[tuple[str, tuple[str, ...]]]:
    """``(study, tasks)`` whose joint runs of ``tasks`` go to ``page``."""
    found = []
    for study in current_studies(results):
        mine = tuple(
            t
            for t in tasks
            if (runs := recorded_runs(results / study, t, "joint"))
            and page_of(study, t, runs) == page
        )
        if mine:
            found.append((study, mine))
    return found


def _title(study: str) -> str:
    return {DEFAULT: "preset=default", "paper": "preset=paper"}.get(study, f"`{study}`")


def _figure_links(
    ctx: Context, study: str, tasks: tuple[str, ...], kind: str = "joint"
) -> list[str]:
    """Image lines of the paper's figures of ``study`` that ``docs/figures/`` holds."""
    names = figures_of((study,)) if study != DEFAULT else figures_of(())
    key = (lambda t: t) if study == DEFAULT else (lambda t: f"{study}/{t}")
    lines = []
    for (k, where, _), target in names.items():
        if k == kind and where in {key(t) for t in tasks} and (ctx.figures / target).exists():
            lines.append(f"![{target}](../figures/{target})")
    return lines


def _table1(ctx: Context) -> list[str]:
    lines = ["## Table 1 (generated)", "", *TABLE1_LEGEND]
    for study, tasks in studies_on(ctx.results, "table1.md"):
        tasks = TASKS if study in (DEFAULT, "paper") else tasks  # a preset's missing task: a row
        heading = f"### Table 1, {_title(study)}"
        lines += joint_table(ctx.results, study, heading, paper=True, tasks=tasks)
        links = _figure_links(ctx, study, tasks)
        if links:
            lines += [
                "",
                f"Trajectories of seed 0, two-stage then joint ({_title(study)}):",
                "",
                *links,
            ]
    if (ctx.figures / RETURN_ERROR_FIGURE).exists():
        lines += [
            "",
            "The plain model's predicted against real return of the two-stage policy per offline",
            "task, every study and task that recorded it, one colour per seed:",
            "",
            f"![{RETURN_ERROR_FIGURE}](../figures/{RETURN_ERROR_FIGURE})",
        ]
    return lines


def _policy(ctx: Context) -> list[str]:
    lines = list(POLICY_LEGEND)
    regimes = [
        s for s in shift_regimes(ctx.results) if recorded_runs(ctx.results / s, "pendulum", PE)
    ]
    for study in (DEFAULT, "paper", *regimes):
        lines += policy_table(ctx.results, study)
        lines += ["", *_figure_links(ctx, study, ("pendulum",), PE)]
    return lines


def _shift(ctx: Context) -> list[str]:
    lines = [
        "Layout as in Table 1 (docs/results/table1.md); only the offline data differ from preset=default."
    ]
    for study, tasks in studies_on(ctx.results, "covariate-shift.md"):
        lines += joint_table(
            ctx.results, study, f"### Covariate shift, regime `{study}`", tasks=tasks
        )
        lines += ["", *_figure_links(ctx, study, tasks)]
    return lines


def _k_iterations(ctx: Context) -> list[str]:
    lines: list[str] = []
    for study, tasks in studies_on(ctx.results, "mm-test.md"):
        runs = [r for t in tasks for _, r in recorded_runs(ctx.results / study, t, "joint")]
        if max(iterations_of(r) for r in runs) > 2:
            lines += joint_table(
                ctx.results, study, f"### More outer iterations, `{study}`", tasks=tasks
            )
            lines += ["", *_figure_links(ctx, study, tasks)]
    return lines


def _budget(ctx: Context) -> list[str]:
    lines: list[str] = []
    for task in TASKS:
        studies = [s for s, tasks in studies_on(ctx.results, "mm-test.md") if task in tasks]
        lines += budget_table(ctx.results, studies, task)
    return lines


def _mm(ctx: Context) -> list[str]:
    studies = [s for s in current_studies(ctx.results) if not s.startswith(ABLATION)]
    return mm_table(ctx.results, studies, (*TASKS, *MUJOCO_TASKS))


def _mujoco(ctx: Context) -> list[str]:
    lines: list[str] = []
    for task in MUJOCO_TASKS:
        lines += joint_table(
            ctx.results, DEFAULT, f"### `task={task}`, preset=default", tasks=(task,)
        )
    return lines


def _ablations(ctx: Context) -> list[str]:
    return [line for task in MUJOCO_TASKS for line in ablation_table(ctx.results, task)]


def _aware(ctx: Context) -> list[str]:
    return [line for task in MUJOCO_TASKS for line in aware_table(ctx.results, task)]


def _aware_summary(ctx: Context) -> list[str]:
    return [line for task in MUJOCO_TASKS for line in aware_summary(ctx.results, task)]


def _penalty(ctx: Context) -> list[str]:
    return [line for task in MUJOCO_TASKS for line in penalty_tables(ctx.results, task)]


def _peers(ctx: Context) -> list[str]:
    return peer_studies(ctx.results)


def _scaling(ctx: Context) -> list[str]:
    return scaling_table(ctx.results)


def _archive(ctx: Context) -> list[str]:
    lines = ["Layout as in Table 1 (docs/results/table1.md)."]
    for study, title, note in archived_studies(ctx.results):
        where = f"{ARCHIVE}/{study}"
        tasks = tuple(t for t in TASKS if recorded_runs(ctx.results / where, t, "joint"))
        if tasks:
            lines += joint_table(
                ctx.results,
                where,
                f"### Table 1, {title}",
                paper=True,
                note=note.rstrip("."),
                tasks=tasks,
            )
        if recorded_runs(ctx.results / where, "pendulum", PE):
            lines += policy_table(ctx.results, where, title, note if not tasks else "")
    return lines


def at_a_glance(results: Path) -> list[str]:
    """One short row per current study and task with joint runs: seeds, the paired verdicts,
    the mean paired difference, the gap closed and the best peer, linking to its page."""
    columns = ("study", "task", "seeds", "joint better / tie / worse", "joint − two-stage")
    columns += ("gap closed: two-stage → joint", "best peer, gap closed", "page")
    # gap closed: the mean over seeds, each against its own oracle where it has one
    lines = header(columns)
    for study in _glance_studies(results):
        for task in (*TASKS, *MUJOCO_TASKS):
            runs = recorded_runs(results / study, task, "joint")
            if not runs or iterations_of(runs[0][1]) < 2:
                continue
            words = [seed_verdict(r).split(" (")[0] for _, r in runs]
            tally = " / ".join(str(words.count(w)) for w in ("joint better", "tie", "joint worse"))
            gaps = [
                (
                    gap_closed(results, study, task, r, two_stage_return(r), seed),
                    gap_closed(results, study, task, r, joint_return(r), seed),
                )
                for seed, r in runs
            ]
            gap = "—"
            if all(None not in g for g in gaps):
                gap = f"{fmt(mean_se([g[0] for g in gaps])[0])} → {fmt(mean_se([g[1] for g in gaps])[0])}"
            page = page_of(study, task, runs)
            lines.append(
                f"| {_title(study)} | {task} | {len(runs)} | {tally} | "
                f"{fmt(mean_se([paired(r)[0] for _, r in runs])[0], signed=True)} | {gap} | "
                f"{_best_peer_gap(results, study, task, dict(runs))} | "
                f"[{page[:-3]}](results/{page}) |"
            )
    return lines


def _glance_studies(results: Path) -> list[str]:
    """The studies of the front page: all current ones but the ablations and the model-aware
    studies (each has its own table on its task's page)."""
    return [s for s in current_studies(results) if not s.startswith((ABLATION, AWARE))]


def _best_peer_gap(results: Path, study: str, task: str, joints: dict) -> str:
    """The peer with the highest mean gap closed over its seeds, e.g. ``td3bc-none, 0.20``."""
    best = None
    for name in peer_names(results, study, task):
        gaps = []
        for seed, peer in recorded_runs(results / study, task, name):
            if seed in joints:
                per_task = peer["last"]["per_task"]
                gaps.append(
                    gap_closed(
                        results, study, task, joints[seed], sum(per_task) / len(per_task), seed
                    )
                )
        if gaps and None not in gaps and (best is None or mean_se(gaps)[0] > best[0]):
            best = (mean_se(gaps)[0], name[len(PEER_PREFIX) :])
    return "—" if best is None else f"`{best[1]}`, {fmt(best[0])}"


def _glance(ctx: Context) -> list[str]:
    return at_a_glance(ctx.results)


def _front_figures(ctx: Context) -> list[str]:
    """The gap closed per seed of every study in the at-a-glance table, and the planning
    curves of each preset's lowest seed and of the runs of more than two outer iterations
    (those that recorded their objective checks)."""
    panels, curves = [], []
    for study in _glance_studies(ctx.results):
        for task in (*TASKS, *MUJOCO_TASKS):
            runs = recorded_runs(ctx.results / study, task, "joint")
            if not runs or iterations_of(runs[0][1]) < 2:
                continue
            bars = [
                (
                    seed,
                    gap_closed(ctx.results, study, task, r, two_stage_return(r), seed),
                    gap_closed(ctx.results, study, task, r, joint_return(r), seed),
                )
                for seed, r in runs
            ]
            if all(b[1] is not None for b in bars) and len(bars) > 1:
                panels.append((f"{_title(study).strip('`')}, {task}", bars))
            checked = any(
                it.get("objective", {}).get("checks") for it in runs[0][1]["iterations"].values()
            )
            if checked and (study in (DEFAULT, "paper") or iterations_of(runs[0][1]) > 2):
                curves.append(
                    (f"{_title(study).strip('`')}, {task}, seed {runs[0][0]}", runs[0][1])
                )
    lines = []
    if panels:
        gap_bars(panels, ctx.figures / GAP_FIGURE)
        lines += [
            "Gap closed, (return − random) / (oracle − random), per seed: two-stage and joint",
            "(dashed: the oracle).",
            "",
            f"![{GAP_FIGURE}](figures/{GAP_FIGURE})",
        ]
    if curves:
        planning_curves(curves, ctx.figures / PLANNING_FIGURE)
        lines += [
            "",
            "Planning curves: the penalised objective J in the model at each check of each",
            "outer iteration's planning phase (dot: the check the phase kept; dashed: the real",
            "return of the iteration's policy).",
            "",
            f"![{PLANNING_FIGURE}](figures/{PLANNING_FIGURE})",
        ]
    return lines


PAGES = {
    "results.md": Page("Results", {"glance": _glance, "figures": _front_figures}),
    "results/table1.md": Page("Table 1 at each preset", {"tables": _table1}),
    "results/policy-evaluation.md": Page("Policy evaluation", {"tables": _policy}),
    "results/covariate-shift.md": Page("Covariate shift", {"tables": _shift}),
    "results/mm-test.md": Page(
        "The MM test and more outer iterations",
        {"mm": _mm, "iterations": _k_iterations, "budget": _budget},
    ),
    "results/halfcheetah.md": Page(
        "HalfCheetah",
        {
            "tables": _mujoco,
            "ablations": _ablations,
            "aware": _aware,
            "aware_summary": _aware_summary,
            "penalty": _penalty,
        },
    ),
    "results/peers.md": Page("Peers: offline RL on the same data", {"tables": _peers}),
    "results/model-studies.md": Page("Model studies", {"scaling": _scaling}),
    "results/archive.md": Page("Archive", {"tables": _archive}),
}
"""Each page of ``docs/`` the report writes, by its path under ``docs/``: its title (for a
page that does not exist yet) and its generated blocks, in order."""
