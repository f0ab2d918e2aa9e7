"""Policy-side phases: penalty and prior, planning, real-BAMDP evaluation, reference bounds."""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from tensordict.nn import TensorDictModuleBase

from iwvi.config import RunConfig, SACConfig, eval_kwargs
from iwvi.evaluation.bounds import evaluate_bounds, oracle_objective
from iwvi.evaluation.prediction import planned_return_error
from iwvi.evaluation.real import evaluate_in_real_bamdp
from iwvi.objectives.penalty import PenaltyLoss
from iwvi.planning import ObjectiveEstimator, paired_difference
from iwvi.tasks.base import TaskFamily
from iwvi.trainers.context import RunContext
from iwvi.trainers.fitting import EarlyStoppedFitter
from iwvi.trainers.phases.base import Phase, fit_prior, record_fit, update_kappa
from iwvi.trainers.signal import calibrate_signal
from iwvi.trainers.state import RunState

__all__ = ["Bounds", "Evaluate", "FitPenaltyAndPrior", "Plan", "bound_check", "oracle_settings"]


@dataclass(frozen=True)
class FitPenaltyAndPrior(Phase):
    """β⁰ of the current encodings, then û, h̃_min-based κ̃ (docs/concepts.md, "Belief updates"
    and "The penalty"), then the error signal's calibration (:func:`calibrate_signal`).

    Reads ``model`` (frozen), ``task_loc``, ``task_log_var``, ``h_min``, ``ratio_weight``;
    writes ``prior``, ``penalty``, ``kappa``, ``signal_calibration``. A VampPrior's fit is recorded as
    ``it<k>/prior``.

    Example:
        >>> FitPenaltyAndPrior("it1/penalty", iteration=1).hook
        'post_penalty_fit'
    """

    hook: ClassVar[str] = "post_penalty_fit"

    def run(self, state: RunState, context: RunContext) -> RunState:
        config = context.config
        fit_prior(state, context, f"it{self.iteration}/prior")
        data = state.data.clone(False)
        data["task_loc"] = state.task_loc.unsqueeze(1).expand(*data.batch_size, -1)
        data["task_log_var"] = state.task_log_var.unsqueeze(1).expand(*data.batch_size, -1)
        net = state.penalty.net
        if not net.input_norm_fitted:
            inputs = data.select("observation", "action", "task_loc", "task_log_var")
            inputs["z"] = data["task_loc"]
            net.fit_input_norm(torch.cat([inputs[key] for key in state.penalty.in_keys], -1))
        state.model.requires_grad_(False)
        try:
            fitter = EarlyStoppedFitter(
                state.penalty,
                PenaltyLoss(state.penalty, state.model),
                config.penalty.fit,
                name=self.name,
                logger=context.logger,
                progress=config.progress,
            )
            nv = state.num_validation
            result = fitter.fit(data[nv:], data[:nv])
        finally:
            state.model.requires_grad_(True)
        record_fit(state, self.name, result)
        update_kappa(state, context, f"it{self.iteration}/kappa")
        state.iteration(self.iteration)["kappa"] = state.kappa
        calibration = calibrate_signal(state, context)
        if calibration is not None:
            state.iteration(self.iteration)["signal"] = calibration
            for key, value in calibration.items():
                context.log_scalar(f"it{self.iteration}/signal_{key}", value, state.completed)
        return state


@dataclass(frozen=True)
class Plan(Phase):
    """SAC in the penalised simulation BAMDP (the paper's Sect. IV-B), warm-started when
    configured; with ``sac.check_every`` the planner returns its best iterate by J. With
    ``objective.accept_if_not_worse`` the MM step (:func:`mm_step`) keeps the new agent only
    if it does not lower the bound; a rejected iteration restores the previous agent (with
    ``objective.mm_test="iteration"``: its policy and the model its belief runs on) and, with
    ``joint.stop="kept"``, makes this iteration the run's last (``last_iteration``).

    Reads everything the planner's env needs (``model``, encodings, ``prior``, ``penalty``,
    ``kappa``), ``policy_state`` (warm start, MM step) and ``kept_agent``; writes
    ``policy_state`` (networks and Adam state), ``kept_agent`` (the agent the next iteration
    starts from), ``last_iteration`` and ``results["iterations"][k]["planning" |
    "objective" | "mm"]``. Every ``checkpoint_every`` transitions it writes the planner's progress to
    ``phase_progress`` and checkpoints the run; a resumed run continues from there
    (``results["phases"][name]["resumed_at"]`` lists the transition counts).

    Example:
        >>> Plan("it1/planning", iteration=1).hook
        'post_planning'
    """

    hook: ClassVar[str] = "post_planning"

    def run(self, state: RunState, context: RunContext) -> RunState:
        config = context.config
        init = state.policy_state if config.joint.warm_start_policy else None
        seed = int(torch.randint(2**31 - 1, ()))
        planner = context.planner(state, init, seed, f"it{self.iteration}/sac")
        saved = state.phase_progress
        if saved is not None and saved["phase"] == self.name:
            planner_state = saved["planner"]
            if "divergence" in saved:  # checkpoints before the Planner protocol kept it here
                planner_state = {**planner_state, "divergence": saved["divergence"]}
            planner.load_phase_state(planner_state)
            resumed = state.phase_record(self.name).setdefault("resumed_at", [])
            resumed.append(planner.transitions)

        def save_progress(planner_state: dict[str, Any]) -> None:
            state.phase_progress = {"phase": self.name, "planner": planner_state}
            context.checkpoint()

        checkpoint = save_progress if context.checkpoint is not None else None
        stats = planner.train(
            progress=config.progress,
            checkpoint=checkpoint,
            checkpoint_every=config.checkpoint_every,
        )
        report = planner.report()
        state.phase_record(self.name).update(report.get("phase", {}))
        warn_about_divergence(self.name, state.phase_record(self.name), stats)
        planned = planner.warm_start_state()
        bad = [k for k, v in flat_tensors(planned) if not torch.isfinite(v).all()]
        if bad:
            raise FloatingPointError(
                f"{self.name}: the planner diverged; non-finite parameters {bad[:3]} after "
                f"{int(stats['transitions'])} transitions (losses: actor "
                f"{stats.get('loss_actor')}, critic {stats.get('loss_qvalue')})"
            )
        record = state.iteration(self.iteration)
        record["planning"] = {k: float(v) for k, v in stats.items()}
        if "objective" in report:
            record["objective"] = report["objective"]
        accept = True
        if state.policy_state is not None and config.objective.accept_if_not_worse:
            record["mm"] = mm_step(state, context, planner.policy, config.objective.mm_test)
            accept = record["mm"]["accepted"]
            for key, value in record["mm"].items():
                if key != "test":
                    context.log_scalar(f"it{self.iteration}/mm/{key}", value, state.completed)
        if accept:
            state.policy_state = planned
        elif config.objective.mm_test == "iteration":
            state.load_agent_state(state.kept_agent)  # acts exactly as before the iteration
        if not accept and config.joint.stop == "kept":
            state.last_iteration = self.iteration
        state.kept_agent = state.agent_state()
        return state


@dataclass(frozen=True)
class Evaluate(Phase):
    """The policy in 100 fresh real tasks (the paper's Sect. V-B), the belief updated online; then how
    wrong the model is where the policy goes: its real against its predicted return in each
    offline task (:func:`~iwvi.evaluation.prediction.planned_return_error`, an analysis
    that reads the tasks' true parameters, skipped when the data have none).

    Reads the policy, the belief, ``model`` and ``task_loc``; writes ``last_evaluation``,
    ``results["iterations"][k]["eval"]``, ``["bound"]`` (:func:`bound_check`) and
    ``["return_error"]``.

    Example:
        >>> Evaluate("it1/evaluation", iteration=1).hook
        'post_evaluation'
    """

    hook: ClassVar[str] = "post_evaluation"

    def run(self, state: RunState, context: RunContext) -> RunState:
        policy, belief = context.policy(state), context.belief(state)
        kwargs = eval_kwargs(context.config, context.device)
        result = evaluate_in_real_bamdp(context.family, policy, belief, keep_rollout=True, **kwargs)
        bad = (~torch.isfinite(result.per_task)).nonzero().flatten().tolist()
        if bad:
            raise FloatingPointError(
                f"{self.name}: the real return is not finite on "
                f"{len(bad)} of {result.per_task.numel()} tasks (first: task {bad[0]})"
            )
        state.last_evaluation = result
        record = state.iteration(self.iteration)
        record["eval"] = result.summary()
        context.log_scalar(f"it{self.iteration}/eval/return", result.mean, state.completed)
        bound = bound_check(state, self.iteration)
        if bound is not None:
            record["bound"] = bound
            gap = bound["objective"] - bound["real"]
            context.log_scalar(
                f"it{self.iteration}/eval/objective_minus_real", gap, state.completed
            )
        if "task_params" not in state.data.keys():
            return state  # a dataset without the true parameters: no model-error analysis
        error = planned_return_error(
            context.learned_bamdp(state, belief),
            state.data["task_params"][:, 0],
            policy,
            gamma=context.config.gamma,
            seed=context.config.seed,
        ).summary()
        record["return_error"] = error
        for key in ("return_mae", "return_bias"):
            context.log_scalar(f"it{self.iteration}/eval/{key}", error[key], state.completed)
        return state


def bound_check(state: RunState, iteration: int) -> dict[str, Any] | None:
    """The in-model J of the agent iteration ``iteration`` evaluated, beside its real return:
    ``objective`` (± ``objective_stderr``; the kept check of its planning, or the previous
    agent's J when the MM step restored it), ``real`` (± ``real_stderr``) and ``holds``:
    J ≤ real + 2 s.e. of their difference (the bound is a bound). ``None`` without objective
    checks.

    Example:
        >>> from types import SimpleNamespace
        >>> record = {"objective": {"kept": {"mean": 5.0, "stderr": 1.0}},
        ...           "eval": {"mean": 4.0, "stderr": 1.0}}
        >>> bound_check(SimpleNamespace(iteration=lambda k: record), 1)["holds"]
        True
    """
    record = state.iteration(iteration)
    kept = record.get("objective", {}).get("kept")
    if kept is None or "eval" not in record:
        return None
    mm = record.get("mm")
    if mm is not None and not mm["accepted"]:
        previous = state.iteration(iteration - 1).get("bound")
        if previous is None:
            return None
        objective, stderr = mm["objective_previous"], previous["objective_stderr"]
    else:
        objective, stderr = kept["mean"], kept["stderr"]
    real, real_stderr = record["eval"]["mean"], record["eval"]["stderr"]
    margin = 2 * math.hypot(stderr, real_stderr)
    return {
        "objective": objective,
        "objective_stderr": stderr,
        "real": real,
        "real_stderr": real_stderr,
        "holds": bool(objective <= real + margin),
    }


@dataclass(frozen=True)
class Bounds(Phase):
    """The random-policy and (optionally) oracle returns on the evaluation tasks; the oracle
    keeps its best checked iterate with ``bounds.oracle_best_iterate`` and ``sac.check_every``.

    Writes ``results["bounds"]``.

    Example:
        >>> Bounds("bounds", iteration=0).name
        'bounds'
    """

    def run(self, state: RunState, context: RunContext) -> RunState:
        config = context.config
        oracle, objective = oracle_settings(config, context.family)
        state.results["bounds"] = evaluate_bounds(
            context.family,
            eval_kwargs(config, context.device),
            random=config.bounds.random,
            oracle_sac=oracle,
            progress=config.progress,
            device=context.device,
            objective=objective,
            update_threads=context.threads.update,
        )
        return state


def oracle_settings(
    config: RunConfig, family: TaskFamily
) -> tuple[SACConfig | None, ObjectiveEstimator | None]:
    """The oracle's SAC config (``None`` without ``bounds.oracle``) and the objective it
    selects its iterate by (``None`` unless ``bounds.oracle_best_iterate`` and
    ``sac.check_every``): real episodes drawn apart from the evaluation tasks.

    Example:
        >>> from iwvi.config import BoundsConfig, RunConfig
        >>> from iwvi.tasks import ViscousPendulum
        >>> sac, objective = oracle_settings(RunConfig(bounds=BoundsConfig(oracle=True,
        ...     oracle_transitions=300_000, oracle_patience=10)), ViscousPendulum())
        >>> sac.total_transitions, sac.check_patience, objective.num_episodes
        (300000, 10, 200)
    """
    if not config.bounds.oracle:
        return None, None
    bounds = config.bounds
    sac = dataclasses.replace(
        config.sac,
        total_transitions=bounds.oracle_transitions,
        check_patience=bounds.oracle_patience,
    )
    if not (config.bounds.oracle_best_iterate and config.sac.check_every):
        return sac, None
    seed = config.objective.seed + config.seed + 1  # apart from the evaluation's streams
    episodes = config.objective.episodes
    return sac, oracle_objective(family, episodes, config.gamma, seed, config.device)


def mm_step(
    state: RunState, context: RunContext, new_policy: TensorDictModuleBase, test: str
) -> dict[str, Any]:
    """The MM step between outer iterations: should the new agent replace the previous one?

    Three estimates of J on the same common random numbers (the estimator's seed, tasks and
    start states; the latent and model noise drawn from the same streams, so only the models
    differ): ``objective_start`` = J(previous policy; previous agent's model, where the
    iteration began), ``objective_previous`` = J(previous policy; new model) and
    ``objective_new`` = J(new policy; new model). Their paired differences are the model step
    (previous − start), the policy step (new − previous) and the whole iteration (new −
    start, their sum). ``test="iteration"`` accepts unless the whole iteration lowers the
    bound by more than the standard error of its paired difference; ``test="policy"`` tests
    the policy step alone. ``difference`` and ``difference_stderr`` are the tested pair.
    """
    objective = context.objective(state)
    new = objective.estimate(new_policy)
    previous = objective.estimate(context.policy(state))  # state.policy_state: the previous
    steps = {"policy_step": paired_difference(new, previous)}
    record: dict[str, Any] = {
        "test": test,
        "objective_new": new.mean,
        "objective_previous": previous.mean,
    }
    if state.kept_agent is not None:
        start_state = state.with_agent(state.kept_agent)
        start = context.objective(start_state).estimate(context.policy(start_state))
        record["objective_start"] = start.mean
        steps["model_step"] = paired_difference(previous, start)
        steps["iteration_step"] = paired_difference(new, start)
    elif test == "iteration":
        raise RuntimeError(
            "objective.mm_test='iteration' needs the agent the iteration started from "
            "(state.kept_agent), which this run's checkpoint predates; resume it with "
            "objective.mm_test=policy"
        )
    for name, step in steps.items():
        record[name], record[f"{name}_stderr"] = step.mean, step.stderr
    tested = steps["iteration_step" if test == "iteration" else "policy_step"]
    record["difference"], record["difference_stderr"] = tested.mean, tested.stderr
    record["accepted"] = bool(tested.mean >= -tested.stderr)
    return record


def flat_tensors(nest: Any, prefix: str = "") -> list[tuple[str, torch.Tensor]]:
    """``(dotted key, tensor)`` of every tensor in a nest of dicts.

    Example:
        >>> [k for k, _ in flat_tensors({"policy": {"w": torch.zeros(1)}, "step": 3})]
        ['policy.w']
    """
    if isinstance(nest, torch.Tensor):
        return [(prefix, nest)]
    if isinstance(nest, dict):
        return [
            pair
            for key, value in nest.items()
            for pair in flat_tensors(value, f"{prefix}.{key}" if prefix else str(key))
        ]
    return []


def warn_about_divergence(name: str, record: dict[str, Any], stats: dict[str, float]) -> None:
    """Warns, naming the phase, when simulated steps had non-finite model predictions (the
    simulation handles them: clipped, ended, punished; docs/concepts.md)."""
    non_finite = record.get("non_finite_steps", 0)
    if non_finite:
        warnings.warn(
            f"{name}: {non_finite} simulated steps (of {int(stats['transitions'])} "
            "transitions) had non-finite model predictions; each ended its episode as a "
            "divergence",
            RuntimeWarning,
            stacklevel=2,
        )
