"""Ready-made trainer ops: figures, progress lines, and ops named by import path.

Example:
    >>> import tempfile
    >>> from iwvi.config import BoundsConfig, EvalConfig, RunConfig
    >>> from iwvi.data import collect_offline_dataset
    >>> from iwvi.tasks import ViscousPendulum
    >>> from iwvi.trainers import RunContext, Trainer, make_run_state
    >>> from iwvi.trainers.phases import Bounds
    >>> cfg = RunConfig(eval=EvalConfig(num_tasks=2), bounds=BoundsConfig(random=True),
    ...                 progress=False)
    >>> family = ViscousPendulum()
    >>> data = collect_offline_dataset(family, num_tasks=25, num_transitions=10)
    >>> trainer = Trainer([Bounds("bounds", 0)], make_run_state(cfg, family, data),
    ...                   RunContext(cfg, family), tempfile.mkdtemp())
    >>> register_hooks_by_path(trainer, ["iwvi.trainers.hooks:register_progress_hooks"])
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence
from pathlib import Path

from iwvi.evaluation import spearman
from iwvi.evaluation.figures import (
    plot_encoding_vs_params,
    plot_fit_curves,
    plot_offline_log_ratio,
    plot_return_error,
    plot_trajectories,
)
from iwvi.planning.update import describe_updates
from iwvi.trainers.phases import Phase
from iwvi.trainers.state import RunState
from iwvi.trainers.trainer import Trainer

__all__ = [
    "describe_mm_step",
    "register_figure_hooks",
    "register_hooks_by_path",
    "register_progress_hooks",
]


def register_figure_hooks(trainer: Trainer, figures: Path) -> None:
    """PNG figures (logged to the run) after each model fit, ratio fit and evaluation, and the
    learning curves at the end; the encoder's Spearman correlations with the true task
    parameters go to ``results["encoder_spearman"]`` and the logger."""
    context = trainer.context
    family, logger = context.family, context.logger

    def log_image(name: str, path: Path, state: RunState) -> None:
        if logger is not None:
            logger.log_image(name, path, step=state.completed)

    def encoding(state: RunState, phase: Phase) -> None:
        if "task_params" not in state.data.keys():
            return  # a dataset without the true parameters: nothing to correlate with
        params = state.data["task_params"][:, 0]  # ground truth, for analysis only
        correlations = {
            f"z{i}_vs_{name}": spearman(state.task_loc[:, i], params[:, j])
            for i in range(state.task_loc.shape[-1])
            for j, name in enumerate(family.param_names)
        }
        state.results.setdefault("encoder_spearman", {})[phase.name] = correlations
        for name, value in correlations.items():
            context.log_scalar(f"{phase.name}/spearman_{name}", value, state.completed)
        path = plot_encoding_vs_params(
            state.task_loc,
            params,
            family.param_names,
            figures / f"{_tag(phase)}_mu_vs_params.png",
            title=f"{phase.name}: encoder mean vs true parameters",
            num_validation=state.num_validation,
        )
        log_image("figures/mu_vs_params", path, state)

    def log_ratio(state: RunState, phase: Phase) -> None:
        path = plot_offline_log_ratio(
            state.data["observation"],
            state.ratio_weight.log(),
            figures / f"{_tag(phase)}_log_w.png",
            title=f"{phase.name}: log ŵ on the offline data",
        )
        log_image("figures/log_w", path, state)

    def trajectories(state: RunState, phase: Phase) -> None:
        evaluation = state.last_evaluation
        path = plot_trajectories(
            evaluation.rollout["observation"],
            family.state_names,
            figures / f"{_tag(phase)}_trajectories.png",
            title=f"{phase.name}: real trajectories (return {evaluation.mean:.2f})",
        )
        log_image("figures/trajectories", path, state)
        error = state.iteration(phase.iteration).get("return_error")
        if error is not None:
            path = plot_return_error(
                error["real_return"],
                error["predicted_return"],
                figures / f"{_tag(phase)}_return_error.png",
                title=f"{phase.name}: model error where the policy goes "
                f"(MAE {error['return_mae']:.2f}, bias {error['return_bias']:+.2f})",
            )
            log_image("figures/return_error", path, state)

    def curves(state: RunState, phase: Phase) -> None:
        path = plot_fit_curves(state.results.get("curves", {}), figures / "learning_curves.png")
        log_image("figures/learning_curves", path, state)

    trainer.register_op("post_model_fit", encoding)
    trainer.register_op("post_ratio_fit", log_ratio)
    trainer.register_op("post_evaluation", trajectories)
    trainer.register_op("post_train", curves)


def register_progress_hooks(trainer: Trainer) -> None:
    """One line per finished phase on stderr (with the return after an evaluation)."""
    total = len(trainer.phases)

    def report(state: RunState, phase: Phase) -> None:
        entry = state.results["phases"].get(phase.name, {})
        seconds = entry.get("seconds", float("nan"))
        extra = ""
        if "bf16" in entry:  # a SAC phase: the precision of its updates
            extra = (
                f"  (updates in {describe_updates(entry['bf16'], entry.get('compiled', False))})"
            )
        if phase.hook == "post_evaluation":
            evaluation = state.last_evaluation
            extra = f"  return {evaluation.mean:.2f} ± {evaluation.stderr:.2f}"
        mm = state.iteration(phase.iteration).get("mm") if phase.hook == "post_planning" else None
        if mm is not None:
            extra += "  " + describe_mm_step(mm)
        print(
            f"[{state.completed}/{total}] {phase.name} done in {seconds:.1f}s{extra}",
            file=sys.stderr,
            flush=True,
        )
        if state.last_iteration == phase.iteration and phase.hook == "post_evaluation":
            print(
                f"joint.stop=kept: iteration {phase.iteration} kept the previous agent; "
                "the loop ends here",
                file=sys.stderr,
                flush=True,
            )

    trainer.register_op("on_checkpoint", report)


def describe_mm_step(mm: dict) -> str:
    """One line for an MM step's record (``results["iterations"][k]["mm"]``).

    Example:
        >>> describe_mm_step({"model_step": -1.1, "model_step_stderr": 0.2, "policy_step": 1.0,
        ...     "policy_step_stderr": 0.3, "iteration_step": -0.1, "iteration_step_stderr": 0.25,
        ...     "accepted": True})
        'MM: model step -1.10 ± 0.20, policy step +1.00 ± 0.30, iteration -0.10 ± 0.25 -> new agent'
    """
    parts = [
        f"{label} {mm[key]:+.2f} ± {mm[key + '_stderr']:.2f}"
        for key, label in (
            ("model_step", "model step"),
            ("policy_step", "policy step"),
            ("iteration_step", "iteration"),
        )
        if key in mm
    ]
    decision = "new agent" if mm["accepted"] else "kept the previous agent"
    return f"MM: {', '.join(parts)} -> {decision}"


def register_hooks_by_path(trainer: Trainer, specs: Sequence[str]) -> None:
    """Calls ``function(trainer)`` for each ``"module:function"`` of ``specs`` (the config's
    ``hooks`` list), so a user's own ops attach without a code change to the recipe."""
    for spec in specs:
        module_name, sep, attr = spec.partition(":")
        if not sep or not module_name or not attr:
            raise ValueError(f"hooks: {spec!r}; expected 'module:function'")
        try:
            register = getattr(importlib.import_module(module_name), attr)
        except (ImportError, AttributeError) as err:
            raise ValueError(f"hooks: {spec!r} does not resolve ({err})") from None
        register(trainer)


def _tag(phase: Phase) -> str:
    return phase.name.replace("/", "_")
