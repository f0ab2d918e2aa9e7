"""Fitting (the shared early-stopped fitter, model fits) and the joint / two-stage trainer."""

from iwvi.trainers.fitting import EarlyStoppedFitter, FitConfig, FitResult
from iwvi.trainers.model_fit import encode_tasks, fit_vae
from iwvi.trainers.prior_fit import VampPriorLoss, fit_vamp_prior

__all__ = [
    "EarlyStoppedFitter",
    "FitConfig",
    "FitResult",
    "VampPriorLoss",
    "encode_tasks",
    "fit_vae",
    "fit_vamp_prior",
]
