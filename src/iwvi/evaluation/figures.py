"""PNG figures of a run: encodings vs task parameters, ŵ over the offline data, trajectories.

Every function returns the saved path; matplotlib runs with the Agg backend (no display).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import torch

__all__ = [
    "plot_behaviour_grid",
    "plot_encoding_vs_params",
    "plot_fit_curves",
    "plot_offline_log_ratio",
    "plot_peer_curve",
    "plot_return_error",
    "plot_return_error_grid",
    "plot_trajectories",
]


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_encoding_vs_params(
    task_loc: torch.Tensor,
    task_params: torch.Tensor,
    param_names,
    path: str | Path,
    title: str = "",
    num_validation: int = 0,
) -> Path:
    """Encoder means μ_m (each latent dim) against each true task parameter (Figs. 4–5).

    The first ``num_validation`` tasks (the validation split) are drawn in orange, the
    training tasks in blue.
    """
    z_dim, p_dim = task_loc.shape[-1], task_params.shape[-1]
    fig, axes = plt.subplots(z_dim, p_dim, figsize=(3.2 * p_dim, 2.8 * z_dim), squeeze=False)
    splits = (("train", slice(num_validation, None), "tab:blue"),)
    if num_validation:
        splits += (("validation", slice(0, num_validation), "tab:orange"),)
    for i in range(z_dim):
        for j in range(p_dim):
            ax = axes[i][j]
            for label, rows, color in splits:
                x, y = task_params[rows, j].cpu(), task_loc[rows, i].cpu()
                ax.scatter(x, y, s=10, color=color, label=label)
            ax.set_xlabel(param_names[j])
            ax.set_ylabel(f"μ_m[{i}]")
    if num_validation:
        axes[0][0].legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)


def plot_offline_log_ratio(
    states: torch.Tensor,
    log_ratio: torch.Tensor,
    path: str | Path,
    dims=(0, 1),
    title: str = "",
    overlay: torch.Tensor | None = None,
) -> Path:
    """Offline states coloured by log ŵ (Fig. 3), optionally under black trajectories
    ``overlay`` ``[tasks, T, state_dim]`` (e.g. the target policy's real behaviour)."""
    fig, ax = plt.subplots(figsize=(5, 4))
    flat_s = states.reshape(-1, states.shape[-1]).cpu()
    flat_w = log_ratio.reshape(-1).cpu()
    order = flat_w.argsort()  # the largest weights drawn last, on top
    art = ax.scatter(
        flat_s[order, dims[0]], flat_s[order, dims[1]], c=flat_w[order], s=2, cmap="viridis"
    )
    if overlay is not None:
        overlay = overlay.cpu()
        for path_states in overlay:
            ax.plot(path_states[:, dims[0]], path_states[:, dims[1]], color="k", lw=0.4)
        # frame the overlaid behaviour (the offline data may spread much wider)
        low, high = overlay[..., dims].amin((0, 1)), overlay[..., dims].amax((0, 1))
        margin = 0.25 * (high - low).clamp_min(1e-3)
        ax.set_xlim(low[0] - margin[0], high[0] + margin[0])
        ax.set_ylim(low[1] - margin[1], high[1] + margin[1])
    fig.colorbar(art, ax=ax, label="log ŵ")
    ax.set_xlabel(f"s[{dims[0]}]")
    ax.set_ylabel(f"s[{dims[1]}]")
    ax.set_title(title)
    return _save(fig, path)


def plot_behaviour_grid(
    real: torch.Tensor,
    simulated: torch.Tensor,
    path: str | Path,
    state_names=("s[0]", "s[1]"),
    dims=(0, 1),
    target=(0.0, 0.0),
    title: str = "",
    max_panels: int = 100,
) -> Path:
    """One panel per task (Figs. 1–2): real trajectory (black line) and model samples.

    Args:
        real: real states ``[M, T, S]``.
        simulated: predicted states ``[M, K, T, S]``; each sample in its own colour.
        path: the PNG to write.
        state_names: axis labels of the two plotted dims.
        dims: the two state dims on the axes.
        target: a red marker (e.g. the upright state).
        title: figure title.
        max_panels: draw the first ``max_panels`` tasks, on a square-ish grid.
    """
    num = min(max_panels, real.shape[0])
    cols = int(num**0.5 + 0.999)
    rows = (num + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(1.6 * cols, 1.4 * rows), squeeze=False)
    colors = plt.cm.tab10.colors
    real, simulated = real.cpu(), simulated.cpu()
    # frame: the real behaviour with a margin (diverging predictions leave the frame)
    low, high = real[..., dims].amin((0, 1)), real[..., dims].amax((0, 1))
    margin = 0.25 * (high - low).clamp_min(1e-3)
    low, high = low - margin, high + margin
    for m, ax in enumerate(axes.flat):
        if m >= num:
            ax.axis("off")
            continue
        for k in range(simulated.shape[1]):
            sample = simulated[m, k]
            ax.scatter(sample[:, dims[0]], sample[:, dims[1]], s=0.6, color=colors[k % 10])
        ax.plot(real[m, :, dims[0]], real[m, :, dims[1]], color="k", lw=0.7)
        ax.scatter([target[0]], [target[1]], s=8, color="red", zorder=3)
        ax.set_xlim(low[0], high[0])
        ax.set_ylim(low[1], high[1])
        ax.tick_params(labelsize=4, length=1)
        ax.set_title(str(m), fontsize=5, pad=1)
    fig.supxlabel(state_names[0], fontsize=8)
    fig.supylabel(state_names[1], fontsize=8)
    fig.suptitle(title, fontsize=9)
    return _save(fig, path)


def plot_trajectories(
    states: torch.Tensor, state_names, path: str | Path, max_tasks: int = 10, title: str = ""
) -> Path:
    """State trajectories ``[tasks, T, S]`` of a policy in the real BAMDP (Figs. 6–7)."""
    num = min(max_tasks, states.shape[0])
    dims = states.shape[-1]
    fig, axes = plt.subplots(
        1, dims, figsize=(3.5 * dims, 2.8), squeeze=False, layout="constrained"
    )
    for d in range(dims):
        ax = axes[0][d]
        for m in range(num):
            ax.plot(states[m, :, d].cpu(), lw=0.8)
        ax.set_xlabel("step")
        ax.set_ylabel(state_names[d])
    fig.suptitle(title)
    return _save(fig, path)


def _return_error_axes(ax, series: Mapping[str, tuple[Any, Any]], title: str) -> None:
    """Predicted against real return, one dot per task and one colour per series, with the
    diagonal (no model error) through the range of all of them."""
    pairs = [(torch.as_tensor(r).cpu(), torch.as_tensor(p).cpu()) for r, p in series.values()]
    for label, (real, predicted) in zip(series, pairs, strict=True):
        ax.scatter(real, predicted, s=10, alpha=0.7, label=label or None)
    values = torch.cat([torch.cat(pair) for pair in pairs])
    low, high = float(values.min()), float(values.max())
    ax.plot([low, high], [low, high], color="grey", lw=0.8)
    ax.set_xlabel("real return")
    ax.set_ylabel("predicted return")
    ax.set_title(title, fontsize=9)
    if any(series):  # labelled series
        ax.legend(fontsize=7)


def plot_return_error(
    real: torch.Tensor, predicted: torch.Tensor, path: str | Path, title: str = ""
) -> Path:
    """Predicted against real return per task (one dot each), with the diagonal: a policy's
    model error where it goes (:func:`~iwvi.evaluation.prediction.planned_return_error`)."""
    fig, ax = plt.subplots(figsize=(3.8, 3.6))
    _return_error_axes(ax, {"": (real, predicted)}, title)
    return _save(fig, path)


def plot_return_error_grid(
    rows: Sequence[Sequence[tuple[str, Mapping[str, tuple[Any, Any]]]]], path: str | Path
) -> Path:
    """Several :func:`plot_return_error` panels, one row of panels per sequence in ``rows``;
    each panel is ``(title, {label: (real, predicted)})``, one colour per label (a seed).

    Example:
        >>> import tempfile
        >>> panel = ("pendulum", {"seed 0": ([-10.0, -12.0], [-9.0, -2.0])})
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     plot_return_error_grid([[panel, panel]], Path(tmp) / "e.png").name
        'e.png'
    """
    if not rows or not all(rows):
        raise ValueError("rows: expected at least one row, each with at least one panel")
    cols = max(len(row) for row in rows)
    fig, axes = plt.subplots(
        len(rows),
        cols,
        figsize=(3.8 * cols, 3.6 * len(rows)),
        squeeze=False,
        layout="constrained",
    )
    for row_axes, row in zip(axes, rows, strict=True):
        for ax, (title, series) in zip(row_axes, row, strict=False):
            _return_error_axes(ax, series, title)
        for ax in row_axes[len(row) :]:
            ax.axis("off")
    return _save(fig, path)


def plot_fit_curves(curves: dict[str, dict[str, list[float]]], path: str | Path) -> Path:
    """Validation loss of every fit of the run, one panel per fit."""
    names = list(curves)
    cols = min(4, max(1, len(names)))
    rows = (len(names) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.4 * rows), squeeze=False)
    for ax, name in zip(axes.flat, names, strict=False):
        history = curves[name]
        ax.plot(history["train_loss"], lw=0.8, label="train")
        ax.plot(history["valid_loss"], lw=0.8, label="valid")
        ax.set_title(name, fontsize=8)
        ax.set_xlabel("epoch", fontsize=7)
    for ax in list(axes.flat)[len(names) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    return _save(fig, path)


def plot_peer_curve(
    history: Sequence[Mapping[str, float]],
    path: str | Path,
    title: str = "",
    references: Mapping[str, float] | None = None,
) -> Path:
    """A peer's evaluated return (± 1 s.e.) against its gradient steps, with horizontal
    ``references`` (e.g. the random policy and the run's joint return)."""
    steps = [h["step"] for h in history]
    mean = torch.tensor([h["mean"] for h in history])
    stderr = torch.tensor([h["stderr"] for h in history])
    fig, ax = plt.subplots(figsize=(4.5, 3.0))
    ax.plot(steps, mean, marker="o", lw=1.2, label="peer (last is reported)")
    ax.fill_between(steps, mean - stderr, mean + stderr, alpha=0.25)
    for (name, value), style in zip((references or {}).items(), ("--", ":", "-."), strict=False):
        ax.axhline(value, ls=style, color="grey", lw=1.0, label=name)
    ax.set_xlabel("gradient steps")
    ax.set_ylabel("discounted return (evaluation tasks)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    return _save(fig, path)
