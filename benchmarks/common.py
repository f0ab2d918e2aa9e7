"""Timing helpers shared by the benchmark scripts."""

from __future__ import annotations

import json
import resource
import time
from collections.abc import Callable
from pathlib import Path

import torch


def setup() -> None:
    """One thread, as every number in this project is measured."""
    torch.set_num_threads(1)


def best_rate(fn: Callable[[], int], repeats: int = 3, min_seconds: float = 0.5) -> float:
    """Best of ``repeats`` of (work units done by ``fn`` per second), each timed ≥ ``min_seconds``."""
    best = 0.0
    for _ in range(repeats):
        done, start = 0, time.perf_counter()
        while True:
            done += fn()
            elapsed = time.perf_counter() - start
            if elapsed >= min_seconds:
                break
        best = max(best, done / elapsed)
    return best


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far (MB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def print_table(rows: list[dict], columns: list[str]) -> None:
    widths = [max(len(c), *(len(_fmt(r.get(c))) for r in rows)) for c in columns]
    print("  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True)))
    for r in rows:
        print("  ".join(_fmt(r.get(c)).ljust(w) for c, w in zip(columns, widths, strict=True)))


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:,.3g}" if abs(value) < 1000 else f"{value:,.0f}"
    return "" if value is None else str(value)


def write_json(rows, path: str | Path) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(rows, indent=2))


def table_rows(module, result) -> list[dict]:
    """A suite's result as table rows: its own ``table_rows`` when it has one."""
    convert = getattr(module, "table_rows", None)
    return convert(result) if convert is not None else list(result)


def comparison_row(
    figure: str, ours: float, baseline: float, baseline_is: str, ratio: float | None = None
) -> dict:
    """One table row; ``ratio`` defaults to ours / baseline (pass it for times: lower is better)."""
    return {
        "figure": figure,
        "ours": ours,
        "baseline": baseline,
        "baseline_is": baseline_is,
        "ratio": ours / baseline if ratio is None else ratio,
        "peak_rss_mb": peak_rss_mb(),
    }
