"""PNG figures of a run: encodings vs task parameters, ŵ over the offline data, trajectories.

Every function returns the saved path; matplotlib runs with the Agg backend (no display).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import torch

__all__ = [
    "plot_encoding_vs_params",
    "plot_fit_curves",
    "plot_offline_log_ratio",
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
) -> Path:
    """Encoder means μ_m (each latent dim) against each true task parameter (Figs. 4–5)."""
    z_dim, p_dim = task_loc.shape[-1], task_params.shape[-1]
    fig, axes = plt.subplots(z_dim, p_dim, figsize=(3.2 * p_dim, 2.8 * z_dim), squeeze=False)
    for i in range(z_dim):
        for j in range(p_dim):
            ax = axes[i][j]
            ax.scatter(task_params[:, j].cpu(), task_loc[:, i].cpu(), s=10)
            ax.set_xlabel(param_names[j])
            ax.set_ylabel(f"μ_m[{i}]")
    fig.suptitle(title)
    return _save(fig, path)


def plot_offline_log_ratio(
    states: torch.Tensor, log_ratio: torch.Tensor, path: str | Path, dims=(0, 1), title: str = ""
) -> Path:
    """Offline states coloured by log ŵ (Fig. 3)."""
    fig, ax = plt.subplots(figsize=(5, 4))
    flat_s = states.reshape(-1, states.shape[-1]).cpu()
    art = ax.scatter(
        flat_s[:, dims[0]], flat_s[:, dims[1]], c=log_ratio.reshape(-1).cpu(), s=2, cmap="viridis"
    )
    fig.colorbar(art, ax=ax, label="log ŵ")
    ax.set_xlabel(f"s[{dims[0]}]")
    ax.set_ylabel(f"s[{dims[1]}]")
    ax.set_title(title)
    return _save(fig, path)


def plot_trajectories(
    states: torch.Tensor, state_names, path: str | Path, max_tasks: int = 10, title: str = ""
) -> Path:
    """State trajectories ``[tasks, T, S]`` of a policy in the real BAMDP (Figs. 6–7)."""
    num = min(max_tasks, states.shape[0])
    dims = states.shape[-1]
    fig, axes = plt.subplots(1, dims, figsize=(3.5 * dims, 2.8), squeeze=False)
    for d in range(dims):
        ax = axes[0][d]
        for m in range(num):
            ax.plot(states[m, :, d].cpu(), lw=0.8)
        ax.set_xlabel("step")
        ax.set_ylabel(state_names[d])
    fig.suptitle(title)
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
