"""Sizes of the BAMDP model (eqs. 3 and 11)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from iwvi.utils.checks import check_field

__all__ = ["AGGREGATIONS", "ModelConfig"]

AGGREGATIONS = ("sum", "mean", "sqrt")
"""Set pooling of the encoder: the sum of eq. (11), the mean, or the sum over √N."""


@dataclass
class ModelConfig:
    """Sizes of the BAMDP model (eqs. 3 and 11)."""

    z_dim: int = 1
    """latent size: 1 for the pendulum, 2 for the cart-pole"""
    decoder_hidden: int = 48
    """width of the decoder's single hidden layer: 48 pendulum, 64 cart-pole"""
    encoder_hidden: tuple[int, ...] = (32, 32, 32)
    """hidden widths of the encoder's per-transition net and of its head"""
    aggregation: str = "sum"
    """set pooling of the encoder: sum (eq. 11), mean or sqrt (sum / √N)"""
    normalize_encoder_inputs: bool = True
    """standardise the encoder's (s, a, Δs) inputs with the training data's statistics"""
    normalize_decoder_inputs: bool = False
    """standardise the decoder's (s, a) inputs with the training data's statistics"""
    min_log_var: float = -8.0
    """floor of every predicted log variance"""
    angle_features: bool = True
    """encoder and decoder see the task family's angles as (sin, cos); the state stays unwrapped"""
    ensemble: int = 1
    """decoders K: the primary (fitted with the encoder by the ELBO; the dynamics and the
    belief's likelihood) and K − 1 members, each refitted on its own bootstrap after every
    model fit, that measure where the model is unsure (``penalty.signal``); 1: one decoder"""
    ensemble_steps: int = 20_000
    """Adam steps (batches of 512) of the members' first fit, from their initialisation"""
    ensemble_refit_steps: int = 2_000
    """Adam steps of each later refit, which continues from the members' current weights"""
    ensemble_lr: float = 3e-3
    """Adam's learning rate of the members' fits (20k steps at 3e-3 fit the offline data as
    well as the primary decoder on HalfCheetah; 3k at 1e-3 left them 4–11 nats worse)"""

    def __post_init__(self) -> None:
        check_field(self, "z_dim", self.z_dim >= 1, "an integer >= 1")
        check_field(self, "decoder_hidden", self.decoder_hidden >= 1, ">= 1")
        widths = self.encoder_hidden
        check_field(self, "encoder_hidden", len(widths) > 0 and min(widths) > 0, "positive widths")
        check_field(self, "aggregation", self.aggregation in AGGREGATIONS, f"one of {AGGREGATIONS}")
        check_field(self, "min_log_var", math.isfinite(self.min_log_var), "a finite float")
        check_field(self, "ensemble", self.ensemble >= 1, "an integer >= 1")
        check_field(self, "ensemble_steps", self.ensemble_steps >= 1, ">= 1")
        check_field(self, "ensemble_refit_steps", self.ensemble_refit_steps >= 1, ">= 1")
        check_field(self, "ensemble_lr", self.ensemble_lr > 0, "> 0")
