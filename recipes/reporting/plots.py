"""The front page's plots, drawn from ``results/``: the gap closed per method and seed, and
the planning curves (the in-model objective's checks) of a run, phase after phase."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from reporting.numbers import joint_return, two_stage_return

__all__ = ["GAP_FIGURE", "PLANNING_FIGURE", "gap_bars", "planning_curves"]

GAP_FIGURE = "gap_closed.png"
PLANNING_FIGURE = "planning_curves.png"

_SAVE = {"dpi": 100, "metadata": {"Software": None}}


def gap_bars(panels: list[tuple[str, list[tuple[int, float, float]]]], path: Path) -> Path:
    """One panel per ``(title, [(seed, two-stage gap, joint gap)])``: a pair of bars per seed."""
    cols = min(3, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
    for ax, (title, bars) in zip(axes.flat, panels, strict=False):
        xs = range(len(bars))
        ax.bar([x - 0.2 for x in xs], [b[1] for b in bars], 0.4, label="two-stage")
        ax.bar([x + 0.2 for x in xs], [b[2] for b in bars], 0.4, label="joint")
        ax.set_xticks(list(xs), [f"seed {b[0]}" for b in bars], fontsize=8)
        ax.axhline(1.0, color="grey", lw=0.8, ls="--")
        ax.axhline(0.0, color="black", lw=0.6)
        ax.set_title(title, fontsize=9)
        ax.set_ylabel("gap closed")
    for ax in list(axes.flat)[len(panels) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, **_SAVE)
    plt.close(fig)
    return path


def planning_curves(runs: list[tuple[str, dict]], path: Path) -> Path:
    """One panel per ``(title, result)``: each outer iteration's objective checks (the
    penalised in-model J) against the planning transitions so far, the kept check marked,
    and the real return each iteration's policy scored as a dashed line."""
    cols = min(3, len(runs))
    rows = -(-len(runs) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.2 * rows), squeeze=False)
    for ax, (title, result) in zip(axes.flat, runs, strict=False):
        offset = 0.0
        for k in sorted(result["iterations"], key=int):
            it = result["iterations"][k]
            checks = it.get("objective", {}).get("checks", [])
            if checks:
                xs = [(offset + c["transitions"]) / 1000 for c in checks]
                line = ax.plot(xs, [c["mean"] for c in checks], label=f"iteration {k}")[0]
                kept = it["objective"].get("kept", {})
                if "transitions" in kept:
                    ax.plot(
                        (offset + kept["transitions"]) / 1000,
                        kept["mean"],
                        "o",
                        color=line.get_color(),
                    )
                if "eval" in it:
                    real = sum(it["eval"]["per_task"]) / len(it["eval"]["per_task"])
                    ax.hlines(real, xs[0], xs[-1], colors=line.get_color(), linestyles="--")
            offset += it.get("planning", {}).get("transitions", 0.0)
        ax.set_title(
            f"{title}\ntwo-stage {two_stage_return(result):.1f}, joint {joint_return(result):.1f}",
            fontsize=9,
        )
        ax.set_xlabel("planning transitions (k)")
        ax.set_ylabel("J in the model (dashed: real)")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(runs) :]:
        ax.axis("off")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, **_SAVE)
    plt.close(fig)
    return path
