"""Fitting (the shared early-stopped fitter, model fits) and the joint / two-stage trainer."""

from iwvi.trainers.fitting import EarlyStoppedFitter, FitConfig, FitResult
from iwvi.trainers.model_fit import encode_tasks, fit_vae

__all__ = ["EarlyStoppedFitter", "FitConfig", "FitResult", "encode_tasks", "fit_vae"]
