"""Where the report finds its inputs: the studies, tasks and seeds of ``results/`` and the
oracle bounds."""

from __future__ import annotations

import json
from pathlib import Path

from iwvi.tasks import variant_settings
from reporting.numbers import mean_se

__all__ = [
    "ABLATION",
    "ARCHIVE",
    "COLLECTED_TASKS",
    "DEFAULT",
    "MUJOCO_TASKS",
    "ORACLE",
    "PAPER",
    "PE",
    "REPO",
    "SHIFT",
    "TASKS",
    "archived_studies",
    "oracle",
    "paper_family",
    "recorded_runs",
    "run_studies",
    "seed_dirs",
    "shift_regimes",
    "studies_named",
]


REPO = Path(__file__).resolve().parents[2]

TASKS = ("pendulum", "cartpole")
"""The tasks of Table 1."""

MUJOCO_TASKS = ("halfcheetah",)
"""The MuJoCo benchmarks, reported in tables of their own."""

COLLECTED_TASKS = (*TASKS, *MUJOCO_TASKS)
"""Every task whose runs are collected into ``results/``."""

SHIFT = "shift_"
"""Covariate-shift regimes: the study directories whose name starts with this."""

DEFAULT = "default"
"""The study of ``preset=default`` runs (their run directories name no study)."""

ORACLE = "oracle"
"""The oracle bounds every study without its own reads: ``results/oracle/<task>/``."""

ARCHIVE = "archive"
"""Runs that later runs replace: ``results/archive/<study>/<task>/``, each study with a
``README.md`` whose heading and first paragraph say what the runs were."""

ABLATION = "ablation_"
"""Studies that change one setting of a ``preset=default`` run: ``results/ablation_*/<task>/``."""

PAPER = {"pendulum": (-53.99, -11.26), "cartpole": (-58.49, -17.77)}
"""Table 1 of the paper: (two-stage, joint), mean over 5 seeds."""

PE = "policy_evaluation"


def seed_dirs(root: Path) -> list[tuple[int, Path]]:
    return sorted((int(p.name[4:]), p) for p in root.glob("seed*") if p.name[4:].isdigit())


def shift_regimes(root: Path, also: tuple[str, ...] = ()) -> list[str]:
    """The sub-directories of ``root`` named ``shift_*`` (or in ``also``), sorted."""
    return sorted({*studies_named(root, SHIFT), *(n for n in also if (root / n).is_dir())})


def studies_named(root: Path, prefix: str) -> list[str]:
    """The sub-directories of ``root`` whose name starts with ``prefix``, sorted."""
    names = (p.name for p in root.iterdir() if p.is_dir()) if root.is_dir() else ()
    return sorted(n for n in names if n.startswith(prefix))


def run_studies(root: Path) -> list[str]:
    """The studies of a runs folder's ``<root>/<study>/<task>/seed<k>`` run directories: every
    sub-directory of ``root`` that is not itself a task and holds a task's directory.

    Example:
        >>> run_studies(Path("/nonexistent"))
        []
    """
    names = (p for p in root.iterdir() if p.is_dir()) if root.is_dir() else ()
    return sorted(
        p.name
        for p in names
        if p.name not in COLLECTED_TASKS and any((p / t).is_dir() for t in COLLECTED_TASKS)
    )


def archived_studies(results: Path) -> list[tuple[str, str, str]]:
    """``(study, title, note)`` of every ``results/archive/<study>/``: the heading and the first
    paragraph of its ``README.md`` (the folder's name and no note without one), sorted."""
    found = []
    for study in studies_named(results / ARCHIVE, ""):
        readme = results / ARCHIVE / study / "README.md"
        title, note = study, ""
        if readme.exists():
            blocks = [b.strip() for b in readme.read_text().split("\n\n") if b.strip()]
            if blocks and blocks[0].startswith("#"):
                title = blocks.pop(0).lstrip("#").strip()
            note = " ".join(blocks[0].split()) if blocks else ""
        found.append((study, title, note))
    return found


def recorded_runs(results: Path, task: str, kind: str) -> list[tuple[int, dict]]:
    """``(seed, result)`` of every ``results/<task>/<kind>_seed<k>.json``, by seed."""
    prefix = f"{kind}_seed"
    paths = {p.stem[len(prefix) :]: p for p in (results / task).glob(f"{prefix}*.json")}
    seeds = sorted((int(seed), p) for seed, p in paths.items() if seed.isdigit())
    return [(seed, json.loads(p.read_text())) for seed, p in seeds]


def paper_family(task: str, runs: list[tuple[int, dict]]) -> bool:
    """Whether every run of ``runs`` drew ``task``'s paper family (its config's ``variant``
    sets nothing the paper's does not; a run without provenance counts as the paper's).

    Example:
        >>> run = lambda v: (0, {"provenance": {"config": {"variant": v}}})
        >>> paper_family("pendulum", [run("authors")]), paper_family("cartpole", [run("authors")])
        (True, False)
    """
    paper = variant_settings(task)
    return all(
        variant_settings(task, r.get("provenance", {}).get("config", {}).get("variant", "paper"))
        == paper
        for _, r in runs
    )


def oracle(
    results: Path, study: str, task: str, shared: bool = True
) -> tuple[float, float, int] | None:
    """Mean, s.e. and number of seeds of the oracle's return on ``task``: the study's own
    ``bounds_seed<k>.json`` files, else (if ``shared``: the study's runs are of the family the
    shared oracle was run on, the paper's) those of ``results/oracle/<task>/``; ``None``
    without any.

    Example:
        >>> oracle(Path("/nonexistent"), "paper", "pendulum") is None
        True
    """
    roots = (results / study, results / ORACLE) if shared else (results / study,)
    for root in dict.fromkeys(roots):
        values = [
            b["oracle"]["mean"] for _, b in recorded_runs(root, task, "bounds") if "oracle" in b
        ]
        if values:
            return (*mean_se(values), len(values))
    return None
