"""Copies every finished run of a runs folder into ``results/<study>/<task>/`` (slim: no
per-epoch learning curves)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from reporting.layout import COLLECTED_TASKS, DEFAULT, ORACLE, PE, run_studies, seed_dirs

__all__ = ["collect"]


def _copy_runs(src: Path, dest: Path, file: str, kind: str, done: Callable[[dict], bool]) -> None:
    """``src/seed<k>/<file>`` to ``dest/<kind>_seed<k>.json`` where ``done(result)``."""
    for seed, path in seed_dirs(src):
        result = json.loads((path / file).read_text()) if (path / file).exists() else {}
        if result and done(result):
            dest.mkdir(parents=True, exist_ok=True)
            slim = {k: v for k, v in result.items() if k != "curves"}
            (dest / f"{kind}_seed{seed}.json").write_text(json.dumps(slim, indent=1) + "\n")


def collect(runs: Path, out_results: Path) -> None:
    """Copies every finished run under ``runs`` into ``out_results``: ``<runs>/<kind>[/<study>]/
    <task>/seed<k>`` to ``<out_results>/<study>/<task>/<kind>_seed<k>.json``, for every study
    folder the runs folder has (:func:`~reporting.layout.run_studies`)."""
    # kind: (its file, tasks, whether a result is finished, where the runs of run dirs that
    # name no study go: preset=default runs to results/default, the oracle to
    # results/oracle, which every study without its own oracle reads)
    kinds = {
        "joint": ("results.json", COLLECTED_TASKS, _joint_done, DEFAULT),
        "bounds": ("bounds.json", COLLECTED_TASKS, lambda r: True, ORACLE),
        PE: ("results.json", ("pendulum",), _predicted, DEFAULT),
    }
    for kind, (file, tasks, done, unnamed) in kinds.items():
        for study in ("", *run_studies(runs / kind)):
            for task in tasks:
                src, dest = runs / kind / study / task, out_results / (study or unnamed) / task
                _copy_runs(src, dest, file, kind, done)


def _joint_done(result: dict) -> bool:
    return "joint_return" in result


def _predicted(result: dict) -> bool:
    return "iw_vi" in result.get("prediction", {})
