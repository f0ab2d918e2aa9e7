"""Where the report finds its inputs: the studies, tasks and seeds of ``results/`` and the
oracle bounds."""

from __future__ import annotations

import json
from pathlib import Path

from iwvi.tasks import variant_settings
from reporting.numbers import mean_se

__all__ = [
    "COLLECTED_TASKS",
    "DEFAULT",
    "MUJOCO_TASKS",
    "PAPER",
    "PAPER_PREVIOUS",
    "PAPER_PREVIOUS_NOTE",
    "PE",
    "REPO",
    "SHIFT",
    "SUPERSEDED",
    "SUPERSEDED_NOTE",
    "TASKS",
    "oracle",
    "paper_family",
    "recorded_runs",
    "seed_dirs",
    "shift_regimes",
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

SUPERSEDED = "superseded"
"""The study of the runs made before the monotone MM loop (``results/superseded/<task>/``)."""

SUPERSEDED_NOTE = (
    "Superseded: made at the defaults of b9dc89a (joint runs) and 0d80c14 (policy evaluation),"
    " before the monotone MM loop, SAC angle features and episode occupancy data"
)

PAPER_PREVIOUS = "paper_previous"
"""The study of the ``preset=paper`` runs made before it followed the authors' code line by line
(``results/paper_previous/<task>/``)."""

PAPER_PREVIOUS_NOTE = (
    "Previous preset=paper: made before 80215ee–cf945bc, which made preset=paper follow the"
    " authors' code where the paper is silent (docs/deviations.md, Presets). These runs fitted"
    " ŵ without scoring its warm start, ŵ and û four tasks a step, every fit with fixed"
    " validation noise; collected > 4N occupancy samples with 4 sub-envs a task from the"
    " initial law; self-normalised ℓ̃ jointly; fed û the task's encoding; took h̃_min at z = μ_m; ran SAC with softplus actor"
    " std, default initialisation and one joint update; and drew the paper's cart-pole"
)

PAPER = {"pendulum": (-53.99, -11.26), "cartpole": (-58.49, -17.77)}
"""Table 1 of the paper: (two-stage, joint), mean over 5 seeds."""

PE = "policy_evaluation"


def seed_dirs(root: Path) -> list[tuple[int, Path]]:
    return sorted((int(p.name[4:]), p) for p in root.glob("seed*") if p.name[4:].isdigit())


def shift_regimes(root: Path, also: tuple[str, ...] = ()) -> list[str]:
    """The sub-directories of ``root`` named ``shift_*`` (or in ``also``), sorted."""
    names = (p.name for p in root.iterdir() if p.is_dir()) if root.is_dir() else ()
    return sorted(n for n in names if n.startswith(SHIFT) or n in also)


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
    shared oracle was run on, the paper's) those of ``results/<task>/``; ``None`` without any.

    Example:
        >>> oracle(Path("/nonexistent"), "paper", "pendulum") is None
        True
    """
    roots = (results / study, results) if shared else (results / study,)
    for root in dict.fromkeys(roots):
        values = [
            b["oracle"]["mean"] for _, b in recorded_runs(root, task, "bounds") if "oracle" in b
        ]
        if values:
            return (*mean_se(values), len(values))
    return None
