"""The report's arithmetic and number format: means and standard errors from the per-task
arrays, the paired verdict."""

from __future__ import annotations

import math

__all__ = ["fmt", "mean_se", "verdict"]


def mean_se(values: list[float]) -> tuple[float, float]:
    """Mean and standard error (``nan`` error for one value).

    Example:
        >>> mean_se([1.0, 3.0])
        (2.0, 1.0)
    """
    n = len(values)
    mean = sum(values) / n
    if n < 2:
        return mean, math.nan
    var = sum((v - mean) ** 2 for v in values) / (n - 1)
    return mean, math.sqrt(var / n)


def fmt(mean: float, se: float | None = None, signed: bool = False) -> str:
    """``−9.43 ± 0.41`` (a real minus sign; no ``±`` without an error; ``+`` if ``signed``).

    Example:
        >>> fmt(-9.432, 0.41), fmt(0.5, math.nan, signed=True)
        ('−9.43 ± 0.41', '+0.50')
    """
    text = f"{mean:+.2f}" if signed else f"{mean:.2f}"
    text = text.replace("-", "−")
    if se is not None and math.isfinite(se):
        text += f" ± {se:.2f}"
    return text


def verdict(mean: float, stderr: float) -> str:
    """One seed's paired test of joint − two-stage: beyond two standard errors either way.

    Example:
        >>> verdict(0.5, 0.2), verdict(0.3, 0.2), verdict(-0.5, 0.2)
        ('joint better', 'tie', 'joint worse')
    """
    if mean > 2 * stderr:
        return "joint better"
    return "joint worse" if mean < -2 * stderr else "tie"


def task_returns(result: dict, k: str) -> list[float] | None:
    """The per-task real returns of outer iteration ``k`` of a run (``None``: not recorded)."""
    evaluation = result.get("iterations", {}).get(k, {}).get("eval", {})
    return evaluation.get("per_task")


def joint_iteration(result: dict) -> str:
    """The iteration whose policy is the run's joint one: ``joint_iteration``, else the last
    evaluated one."""
    if "joint_iteration" in result:
        return str(result["joint_iteration"])
    evaluated = [k for k, it in result.get("iterations", {}).items() if "eval" in it]
    return max(evaluated, key=int) if evaluated else "2"


def mean_return(result: dict, k: str, stored: str | None = None) -> float:
    """The mean of iteration ``k``'s per-task returns; a stored summary (the iteration's
    ``eval.mean``, else ``result[stored]``) only where the run recorded no per-task returns.

    Example:
        >>> run = {"iterations": {"1": {"eval": {"per_task": [-2.0, -4.0], "mean": -1.0}}}}
        >>> mean_return(run, "1"), mean_return({"x": -9.0}, "1", "x")
        (-3.0, -9.0)
    """
    values = task_returns(result, k)
    if values:
        return mean_se(values)[0]
    evaluation = result.get("iterations", {}).get(k, {}).get("eval", {})
    return evaluation["mean"] if "mean" in evaluation else result[stored]


def two_stage_return(result: dict) -> float:
    """Two-stage = iteration 1, from its per-task returns."""
    return mean_return(result, "1", "two_stage_return")


def joint_return(result: dict) -> float:
    """Joint = :func:`joint_iteration`, from its per-task returns."""
    return mean_return(result, joint_iteration(result), "joint_return")


def paired(result: dict, k: str | None = None) -> tuple[float, float]:
    """Mean and standard error over the tasks of iteration ``k`` − two-stage, task by task
    (``k=None``: the joint iteration); the stored ``paired_difference`` only where the run
    recorded no per-task returns.

    Example:
        >>> run = {"iterations": {"1": {"eval": {"per_task": [0.0, 1.0, 2.0]}},
        ...                       "2": {"eval": {"per_task": [1.0, 3.0, 2.0]}}}}
        >>> paired(run)
        (1.0, 0.5773502691896257)
    """
    k = joint_iteration(result) if k is None else k
    first, last = task_returns(result, "1"), task_returns(result, k)
    if first and last:
        return mean_se([b - a for a, b in zip(first, last, strict=True)])
    stored = result.get("iterations", {}).get(k, {}).get("paired_difference")
    stored = stored if stored is not None else result["paired_difference"]
    return stored["mean"], stored["stderr"]
