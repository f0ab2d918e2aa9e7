"""Settings of an early-stopped fit (every model fit in iwvi goes through one fitter)."""

from __future__ import annotations

from dataclasses import dataclass

from iwvi.utils.checks import check_field

__all__ = ["FIT_KEEP", "VALID_NOISE", "VAMP_FIT", "FitConfig"]


FIT_KEEP = ("best", "last")
"""Which epoch's parameters an early-stopped fit returns."""

VALID_NOISE = ("fixed", "fresh")
"""The random numbers of a fit's validation loss: the same at every epoch, or new ones."""


@dataclass
class FitConfig:
    """Optimisation settings of one early-stopped fit (defaults: the paper's appendix)."""

    lr: float = 5e-4
    """Adam learning rate"""
    patience: int = 100
    """epochs without a validation improvement before stopping"""
    max_epochs: int = 20_000
    """hard cap on epochs"""
    tasks_per_step: int | None = 4
    """tasks per gradient step (the authors' code: 1); None puts all training tasks in one step"""
    min_delta: float = 0.0
    """an improvement must lower the best validation loss by more than this"""
    score_initial: bool = True
    """score the model as it comes in as epoch 0, so a warm start that no epoch improves on
    is kept (off: the best of epochs 1, 2, ... is restored even when all are worse)"""
    keep: str = "best"
    """best: restore the best-scoring epoch's parameters; last: keep the final epoch's (the
    authors' code); early stopping decides when to stop either way"""
    valid_noise: str = "fixed"
    """fixed: the validation loss draws the same random numbers (z ~ q_m) at every epoch, so
    epochs are compared on common noise; fresh: new ones each epoch (the authors' code)"""

    def __post_init__(self) -> None:
        for name in ("lr", "patience", "max_epochs"):
            check_field(self, name, getattr(self, name) > 0, "> 0")
        if self.tasks_per_step is not None:
            check_field(self, "tasks_per_step", self.tasks_per_step >= 1, ">= 1 or None")
        check_field(self, "min_delta", self.min_delta >= 0, ">= 0")
        check_field(self, "keep", self.keep in FIT_KEEP, f"one of {FIT_KEEP}")
        check_field(self, "valid_noise", self.valid_noise in VALID_NOISE, f"one of {VALID_NOISE}")


VAMP_FIT = FitConfig(lr=1e-2, patience=50, max_epochs=1000, tasks_per_step=None)
"""Default optimisation of the VampPrior's pseudo-inputs: full-batch Adam steps, early-stopped."""
