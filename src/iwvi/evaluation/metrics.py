"""Small statistics used in reports and tests."""

from __future__ import annotations

import torch

__all__ = ["auroc", "spearman"]


def _ranks(x: torch.Tensor) -> torch.Tensor:
    order = x.argsort()
    ranks = torch.empty_like(x, dtype=torch.float64)
    ranks[order] = torch.arange(len(x), dtype=torch.float64, device=x.device)
    # average the ranks of ties
    values, inverse = torch.unique(x, return_inverse=True)
    sums = torch.zeros(len(values), dtype=torch.float64, device=x.device).index_add_(
        0, inverse, ranks
    )
    counts = torch.bincount(inverse, minlength=len(values)).to(torch.float64)
    return (sums / counts)[inverse]


def spearman(x: torch.Tensor, y: torch.Tensor) -> float:
    """Spearman rank correlation of two 1-D tensors (ties get average ranks).

    Example:
        >>> round(spearman(torch.tensor([1.0, 2.0, 3.0]), torch.tensor([10.0, 20.0, 15.0])), 6)
        0.5
    """
    rx, ry = _ranks(x.flatten()), _ranks(y.flatten())
    rx, ry = rx - rx.mean(), ry - ry.mean()
    return float((rx * ry).sum() / (rx.norm() * ry.norm()).clamp_min(1e-300))


def auroc(score: torch.Tensor, positive: torch.Tensor) -> float:
    """Area under the ROC curve of ``score`` for the boolean labels ``positive``: the chance
    that a positive scores above a negative (ties count half); NaN if a class is empty.

    Example:
        >>> auroc(torch.tensor([0.1, 0.4, 0.35, 0.8]), torch.tensor([False, False, True, True]))
        0.75
    """
    score, positive = score.flatten(), positive.flatten().bool()
    num_pos = int(positive.sum())
    num_neg = positive.numel() - num_pos
    if num_pos == 0 or num_neg == 0:
        return float("nan")
    rank_sum = float(_ranks(score)[positive].sum()) + num_pos  # 1-based ranks
    return (rank_sum - num_pos * (num_pos + 1) / 2) / (num_pos * num_neg)
