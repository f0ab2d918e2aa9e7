"""The phases of a run: small named steps with explicit reads and writes of the run state."""

from iwvi.trainers.phases.base import Phase
from iwvi.trainers.phases.model import FitModel, FitRatio
from iwvi.trainers.phases.policy import Bounds, Evaluate, FitPenaltyAndPrior, Plan

__all__ = ["Bounds", "Evaluate", "FitModel", "FitPenaltyAndPrior", "FitRatio", "Phase", "Plan"]
