"""The model studies' tables: the scaling study (``python -m studies.scaling``), read from
``results/scaling/pendulum/scaling.json`` (its ``points`` and ``fits``).

One row per (piece, variant, axis) of the study's ``fits``, in their order: the range of the
axis, the time per call at the smallest and the largest size, the time per unit of work (per
transition, pair or env) at the largest, the growth of time per call (the log-log slopes over
all points and over the upper half; for ``z_dim``, the factor per added dimension between
consecutive points, or ``flat``) and the peak RSS increase at the largest size."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

from reporting.joint_tables import header

__all__ = ["SCALING", "SCALING_STUDY", "scaling_rows", "scaling_table"]

SCALING_STUDY = "scaling"
"""The folder of ``results/`` the scaling study's output goes to: no training study."""

SCALING = Path(SCALING_STUDY, "pendulum", "scaling.json")
"""Where under ``results/`` the scaling study's output lives (pendulum sizes)."""

PIECES = {
    ("elbo", ""): "ELBO step",
    ("ratio", ""): "ratio step",
    ("belief", "grid"): "grid belief",
    ("belief", "filter"): "filter belief",
    ("belief", "variational"): "variational belief",
    ("sim_env", "grid"): "sim env step",
}
"""The table's name of each (piece, variant); any other is named ``piece/variant``."""

NOTES = {
    ("belief", "grid", "B"): "64 points",
    ("belief", "variational", "B"): "horizon 200",
    ("belief", "grid", "z_dim"): "64, 16², 8³ points",
    ("belief", "filter", "z_dim"): "3^d nodes",
    ("belief", "variational", "z_dim"): "5^d nodes",
    ("sim_env", "grid", "z_dim"): "grid",
}
"""What a row holds fixed beyond the recorded sizes: the updaters' defaults of the study."""

BLOCKED = {("belief", "grid", "B")}
"""Rows whose memory stays small because the updater computes its intermediate in blocks."""

FLAT = 0.2
"""A row whose time slopes (all points and upper half) are both below this is ``flat``."""

SIZE_NAMES = {"z": "z_dim"}


def _sig(x: float, digits: int = 3) -> str:
    """``x`` to ``digits`` significant figures, trailing zeros kept.

    Example:
        >>> _sig(2.004), _sig(0.7676), _sig(599.2), _sig(12.86)
        ('2.00', '0.768', '599', '12.9')
    """
    places = max(0, digits - 1 - math.floor(math.log10(abs(x)))) if x else digits - 1
    return f"{x:.{places}f}"


def _seconds(value: float) -> tuple[str, str]:
    """``(number, unit)``: seconds from 1 s up, milliseconds below."""
    return (_sig(value), "s") if value >= 1 else (_sig(1e3 * value), "ms")


def _span(first: float, last: float) -> str:
    """``2.31 ms → 1.00 s``, or ``1.75 → 48.9 ms`` when both share a unit."""
    (a, ua), (b, ub) = _seconds(first), _seconds(last)
    return f"{a} → {b} {ub}" if ua == ub else f"{a} {ua} → {b} {ub}"


def _per_unit(us: float, unit: str) -> str:
    """``2.00 µs/transition``; from 1,000 µs up in ms."""
    return f"{_sig(us)} µs/{unit}" if us < 1e3 else f"{_sig(us / 1e3)} ms/{unit}"


def _slope(value: float) -> str:
    return f"{value:.2f}".replace("-", "−")


def _per_dim(points: list[dict]) -> list[float]:
    """The factor of time per call per added dimension between consecutive ``z_dim`` points."""
    return [
        (b["seconds"] / a["seconds"]) ** (1 / (b["value"] - a["value"]))
        for a, b in itertools.pairwise(points)
    ]


def _growth(fit: dict, points: list[dict]) -> str:
    flat = abs(fit["time_slope"]) < FLAT and abs(fit["time_slope_upper"]) < FLAT
    if fit["axis"] != "z_dim":
        slopes = f"{_slope(fit['time_slope'])} / {_slope(fit['time_slope_upper'])}"
        return f"{slopes} (flat)" if flat else slopes
    if flat:
        return "flat"
    factors = [f"×{v:.1f}" for v in _per_dim(points)]
    if len(factors) > 3:
        factors = [f"{factors[0]} → {factors[-1]}"]
    joined = " and ".join(factors) if len(factors) == 2 else ", ".join(factors)
    return f"{joined} per dim"


def _fixed(fit: dict, points: list[dict]) -> str:
    """The sizes the row holds fixed, e.g. ``N = 50, z_dim = 1``, then its note."""
    sizes = {k: v for k, v in points[0]["sizes"].items() if SIZE_NAMES.get(k, k) != fit["axis"]}
    parts = [f"{SIZE_NAMES.get(k, k)} = {v:,}" for k, v in sizes.items()]
    note = NOTES.get((fit["piece"], fit["variant"], fit["axis"]))
    return ", ".join(parts) + (f"; {note}" if note else "")


def _memory(fit: dict, last: dict) -> str:
    """The peak RSS increase at the largest size; per unit of work along ``M`` (where the
    whole ``M × N`` batch is one step's)."""
    text = f"{last['mem_mb']:.0f} MB"
    key = (fit["piece"], fit["variant"], fit["axis"])
    if fit["axis"] == "M" and fit["piece"] in ("elbo", "ratio"):
        units = last["seconds"] * 1e6 / last["us_per_unit"]
        text += f" (≈ {_sig(1e3 * last['mem_mb'] / units, 2)} kB per {last['unit']})"
    elif key in BLOCKED:
        text += " (blocked)"
    return text


def scaling_rows(study: dict) -> list[str]:
    """The table of a scaling study's output (``{"points": [...], "fits": [...]}``).

    Example:
        >>> point = lambda v, s, mem: {"piece": "elbo", "variant": "", "axis": "M", "value": v,
        ...     "sizes": {"N": 50, "z": 1, "M": v}, "seconds": s, "unit": "transition",
        ...     "us_per_unit": 1e6 * s / (50 * v), "mem_mb": mem}
        >>> fit = {"piece": "elbo", "variant": "", "axis": "M", "time_slope": 0.9,
        ...     "time_slope_upper": 1.0}
        >>> scaling_rows({"points": [point(10, 0.002, 1.0), point(1000, 0.1, 75.0)],
        ...     "fits": [fit]})[-1]
        '| ELBO step | M (N = 50, z_dim = 1) | 10 → 1,000 | 2.00 → 100 ms | 2.00 µs/transition | 0.90 / 1.00 | 75 MB (≈ 1.5 kB per transition) |'
    """
    columns = ("piece", "axis (fixed)", "range", "time per call, smallest → largest")
    columns += ("per unit at the largest", "slope (all / upper half)")
    lines = header((*columns, "peak RSS increase at the largest"))
    for fit in study["fits"]:
        key = (fit["piece"], fit["variant"], fit["axis"])
        points = [p for p in study["points"] if (p["piece"], p["variant"], p["axis"]) == key]
        first, last = points[0], points[-1]
        per_unit = _per_unit(last["us_per_unit"], last["unit"])
        if fit["piece"] == "sim_env" and fit["axis"] == "B":
            per_unit += f" ({1e6 / last['us_per_unit'] / 1e3:.0f}k transitions/s)"
        cells = (
            PIECES.get(key[:2], "/".join(k for k in key[:2] if k)),
            f"{fit['axis']} ({_fixed(fit, points)})",
            f"{first['value']:,} → {last['value']:,}",
            _span(first["seconds"], last["seconds"]),
            per_unit,
            _growth(fit, points),
            _memory(fit, last),
        )
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def scaling_table(results: Path) -> list[str]:
    """The scaling table from ``results/scaling/pendulum/scaling.json``, and where its points
    are; a line saying it is not recorded without the file.

    Example:
        >>> scaling_table(Path("/nonexistent"))
        ['Not recorded yet (no `results/scaling/pendulum/scaling.json`).']
    """
    path = results / SCALING
    where = Path("results", SCALING).as_posix()
    if not path.exists():
        return [f"Not recorded yet (no `{where}`)."]
    lines = scaling_rows(json.loads(path.read_text()))
    return [
        *lines,
        "",
        f"Every point, per-unit times included, is in `{where}` (`points`, `fits`).",
    ]
