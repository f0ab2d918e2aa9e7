"""The policy-evaluation tables (Sect. V-A): the plain and importance-weighted model's
return error per seed."""

from __future__ import annotations

from pathlib import Path

from reporting.joint_tables import header, not_run
from reporting.layout import DEFAULT, PE, recorded_runs, shift_regimes
from reporting.numbers import fmt, mean_se, verdict

__all__ = ["POLICY_COLUMNS", "POLICY_LEGEND", "error_cut", "policy_evaluation", "policy_table"]


POLICY_COLUMNS = (
    *("seed", "return MAE, standard VI", "return MAE, IW-VI", "RMSE standard / IW"),
    "error cut by IW (paired per task)",
    "Spearman ρ(μ, viscosity), absolute (the sign of z is arbitrary): standard / IW",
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


def policy_table(results: Path, study: str, title: str | None = None, note: str = "") -> list[str]:
    """The policy-evaluation seeds of one study (``results/<study>/pendulum/``), under
    ``### Policy evaluation, <title>`` (``note`` above the table)."""
    titles = {DEFAULT: "preset=default", "paper": "preset=paper"}
    title = title or titles.get(study, f"regime `{study}`")
    lines = ["", f"### Policy evaluation, {title}", ""]
    if note:
        lines += [note, ""]
    found = recorded_runs(results / study, "pendulum", PE)
    if not found:
        return [*lines, not_run(Path(study, "pendulum", f"{PE}_seed<k>.json"))]
    lines += header(POLICY_COLUMNS)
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


POLICY_LEGEND = [
    "Target policy: swing-up with a PD catch designed for zero viscosity, from (π, 0), in",
    "each of the 100 offline tasks. Return error: |predicted − real| discounted return per",
    "task (prediction = mean of 8 model samples with z = μ_m), averaged over the 100 tasks.",
]


def policy_evaluation(results: Path) -> list[str]:
    """Policy evaluation at both presets, then per regime run."""
    lines = ["", *POLICY_LEGEND]
    regimes = [s for s in shift_regimes(results) if recorded_runs(results / s, "pendulum", PE)]
    for study in (DEFAULT, "paper", *regimes):
        lines += policy_table(results, study)
    return lines
