"""Losses: the (weighted) ELBO, the density-ratio loss, the penalty regression, κ̃."""

from iwvi.objectives.elbo import ELBOLoss, gaussian_kl_to_standard

__all__ = ["ELBOLoss", "gaussian_kl_to_standard"]
