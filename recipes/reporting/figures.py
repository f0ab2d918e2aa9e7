"""The report's figures: the paper's figures copied from the runs, and the plain model's
return error where the two-stage policy goes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from iwvi.evaluation.figures import plot_return_error_grid
from reporting.layout import DEFAULT, PE, TASKS, recorded_runs, seed_dirs, shift_regimes

__all__ = [
    "DEFAULT_FIGURES",
    "FIGURE_SOURCES",
    "JOINT_TRAJECTORIES",
    "OVER_PREDICTED",
    "RETURN_ERROR_FIGURE",
    "copy_figures",
    "figures_of",
    "return_error_figure",
    "return_error_panel",
]


JOINT_TRAJECTORIES = "it{joint}_evaluation_trajectories.png"
"""The joint policy's trajectories: the figure of the iteration a run returned as joint
(``results["joint_iteration"]``: 2 for Algorithm 2 at K = 2, the last kept one at larger K)."""

DEFAULT_FIGURES = {
    # (run kind, task, figure in the run dir) -> name under docs/figures
    (PE, "pendulum", "fig1_standard_vi_behaviour.png"): "fig1_standard_vi.png",
    (PE, "pendulum", "fig2_iw_vi_behaviour.png"): "fig2_iw_vi.png",
    (PE, "pendulum", "fig3_log_w.png"): "fig3_log_w.png",
    (PE, "pendulum", "fig4_standard_vi_mu_vs_viscosity.png"): "fig4_mu_standard_vi.png",
    (PE, "pendulum", "fig5_iw_vi_mu_vs_viscosity.png"): "fig5_mu_iw_vi.png",
    ("joint", "pendulum", "it1_evaluation_trajectories.png"): "fig6_two_stage_trajectories.png",
    ("joint", "pendulum", JOINT_TRAJECTORIES): "fig7_joint_trajectories.png",
    ("joint", "cartpole", "it1_evaluation_trajectories.png"): "cartpole_two_stage_trajectories.png",
    ("joint", "cartpole", JOINT_TRAJECTORIES): "cartpole_joint_trajectories.png",
}


def figures_of(studies: tuple[str, ...]) -> dict[tuple[str, str, str], str]:
    """The paper's figures of ``preset=default`` runs, and of each study in ``studies`` as
    ``<name>_<study>.png``: ``(run kind, study/task, figure in the run dir) -> docs name``.

    Example:
        >>> figures_of(("paper",))[("joint", "paper/pendulum", JOINT_TRAJECTORIES)]
        'fig7_joint_trajectories_paper.png'
    """
    figures = dict(DEFAULT_FIGURES)
    for study in studies:
        for (kind, task, name), target in DEFAULT_FIGURES.items():
            figures[kind, f"{study}/{task}", name] = target.replace(".png", f"_{study}.png")
    return figures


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
    found_regimes = {
        r for root in runs for kind in ("joint", PE) for r in shift_regimes(root / kind)
    }
    for (kind, task, name), target in figures_of(
        ("paper", *sorted({*found_regimes, *recorded}))
    ).items():
        # the lowest finished seed (with a results.json) that has the figure
        found = sorted(
            (seed, source)
            for root in runs
            for seed, path in seed_dirs(root / kind / task)
            if (path / "results.json").exists()
            and (source := path / "figures" / _run_figure(name, path)).exists()
        )
        earlier = sources.get(target) if (dest / target).exists() else None
        if found and (earlier is None or found[0][0] <= earlier):
            seed, source = found[0]
            shutil.copyfile(source, dest / target)
            sources[target] = seed
            lines.append(
                f"- [{target}](figures/{target}) ({kind}, {task}, seed {seed}: `{source.name}`)"
            )
        elif (dest / target).exists():
            from_seed = "" if earlier is None else f", seed {earlier}"
            lines.append(
                f"- [{target}](figures/{target}) ({kind}, {task}{from_seed}: an earlier report's)"
            )
    sources_file.write_text(json.dumps(dict(sorted(sources.items())), indent=1) + "\n")
    return lines


def _run_figure(name: str, run_dir: Path) -> str:
    """``name`` with the run's joint iteration filled in (see :data:`JOINT_TRAJECTORIES`)."""
    if "{joint}" not in name:
        return name
    result = json.loads((run_dir / "results.json").read_text())
    return name.format(joint=result.get("joint_iteration", 2))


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
    names = {DEFAULT: "preset=default", "paper": "preset=paper"}
    name = names.get(study, study)
    title = f"{name}, {task}: MAE {mae:.2f}\n{over} of {len(gaps)} over-predicted by > {OVER_PREDICTED:g}"
    return title, series


def return_error_figure(results: Path, dest: Path) -> list[str]:
    """The plain model's predicted against real return of the two-stage policy per offline
    task (``iterations/1/return_error`` of ``results/<study>/<task>/joint_seed<k>.json``), one
    row of panels per task and one panel per study, as ``dest/two_stage_return_error.png``;
    its line for the figure list (none without such records)."""
    studies = (DEFAULT, "paper", *shift_regimes(results))
    rows = []
    for task in TASKS:
        panels = [
            return_error_panel(s, task, recorded_runs(results / s, task, "joint")) for s in studies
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
