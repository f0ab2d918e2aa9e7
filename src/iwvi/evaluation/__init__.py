"""Evaluation in the real BAMDP, the policy-evaluation experiment, figures and metrics."""

from iwvi.evaluation.error_signals import (
    ensemble_nll,
    error_signals,
    fit_decoder_ensemble,
    signal_summary,
)
from iwvi.evaluation.metrics import auroc, spearman
from iwvi.evaluation.penalty_check import PenaltyCheck, planned_penalty_check
from iwvi.evaluation.real import (
    EvalResult,
    discounted_returns,
    evaluate_in_real_bamdp,
    make_evaluation_env,
)

__all__ = [
    "EvalResult",
    "PenaltyCheck",
    "auroc",
    "discounted_returns",
    "ensemble_nll",
    "error_signals",
    "evaluate_in_real_bamdp",
    "fit_decoder_ensemble",
    "make_evaluation_env",
    "planned_penalty_check",
    "signal_summary",
    "spearman",
]
