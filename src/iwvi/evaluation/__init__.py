"""Evaluation in the real BAMDP, the policy-evaluation experiment, figures and metrics."""

from iwvi.evaluation.metrics import spearman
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
    "discounted_returns",
    "evaluate_in_real_bamdp",
    "make_evaluation_env",
    "planned_penalty_check",
    "spearman",
]
