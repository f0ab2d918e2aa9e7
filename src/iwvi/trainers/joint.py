"""The joint-optimisation trainer: Algorithm 2 with Algorithm 3 inside, as checkpointed phases.

Two-stage optimisation (Algorithm 1) is this trainer with ``joint.outer_iterations = 1``.
"""

from __future__ import annotations

import dataclasses
import json
import resource
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase

from iwvi.config import RunConfig, eval_kwargs
from iwvi.data.offline import split_tasks
from iwvi.data.simulated import collect_simulated_occupancy
from iwvi.data.validate import validate_dataset
from iwvi.envs.simulation import SimulationBAMDPEnv, offline_state_bound
from iwvi.evaluation.bounds import evaluate_bounds
from iwvi.evaluation.real import EvalResult, evaluate_in_real_bamdp
from iwvi.models.bamdp import BAMDPModel, aggregate_posterior_gaussian
from iwvi.models.conditioned import DensityRatioModel, PenaltyModel
from iwvi.models.prior import GaussianMixture
from iwvi.objectives.penalty import PenaltyLoss, kappa, min_nll, model_nll
from iwvi.objectives.ratio import DensityRatioLoss
from iwvi.planning import SACPlanner
from iwvi.tasks.base import TaskFamily
from iwvi.trainers.builders import make_belief
from iwvi.trainers.checkpoint import ensure_writable_dir, load_checkpoint, save_checkpoint
from iwvi.trainers.fitting import EarlyStoppedFitter, FitResult
from iwvi.trainers.model_fit import fit_vae
from iwvi.trainers.prior_fit import fit_vamp_prior
from iwvi.utils.logging import SafeLogger

__all__ = ["HOOK_POINTS", "JointTrainer", "Phase"]

HOOK_POINTS = (
    "pre_phase",
    "post_phase",
    "post_model_fit",
    "post_ratio_fit",
    "post_penalty_fit",
    "post_planning",
    "post_evaluation",
    "on_checkpoint",
    "post_train",
)
"""Where :meth:`JointTrainer.register_op` can attach an operation."""

POLICY_OBS_KEYS = ("observation", ("belief", "loc"), ("belief", "log_var"))
"""What the planned policy sees: the augmented state (s, μ_b, log σ²_b)."""


@dataclass(frozen=True)
class Phase:
    """One checkpointed step of the run."""

    name: str
    """unique name, also the prefix of its logged scalars (e.g. ``it2/iw3/ratio``)"""
    iteration: int
    """outer iteration (1-based); 0 for the bounds"""
    run: Callable[[], None]


class JointTrainer:
    """Alternates (importance-weighted) model fitting and SAC planning (Algorithms 2 and 3).

    The run is a list of phases — ``bounds``, then per outer iteration ``i``: the model fit
    (plain VAE at ``i = 1``; otherwise ``iw_iterations`` rounds of simulated data → ratio fit →
    weighted VAE), the penalty fit (β⁰'s Gaussian, û, h̃_min, κ̃), planning and evaluation.
    After each phase the whole state is checkpointed; :meth:`train` on a run directory that
    holds a checkpoint resumes after the last finished phase. Every phase reseeds torch from
    ``(seed, phase index)``, so a resumed run gives the same result as an uninterrupted one.

    Logging, checkpoint notifications, figures and anything else are operations attached to
    the hook points of :data:`HOOK_POINTS` with :meth:`register_op`, in the manner of
    ``torchrl.trainers.Trainer.register_op``; each op receives the trainer and the
    :class:`Phase`.

    Args:
        config: the run's :class:`~iwvi.config.RunConfig`.
        family: the task family of the data.
        data: the ``[M, N]`` offline dataset (validated here).
        run_dir: where the checkpoint and ``results.json`` are written.
        logger: a ``torchrl.record.loggers.Logger`` (or ``None``), wrapped in a
            :class:`~iwvi.utils.SafeLogger`: its failures become warnings.
        target_policy: policy evaluation (Sect. V-A) instead of optimisation: the model is
            fitted for this fixed policy (it generates the simulated occupancy data of every
            importance-weighted round) and the run has no penalty, planning or evaluation
            phases.
    """

    def __init__(
        self,
        config: RunConfig,
        family: TaskFamily,
        data: TensorDictBase,
        run_dir: str | Path,
        logger=None,
        target_policy: TensorDictModuleBase | None = None,
    ) -> None:
        if logger is not None and not isinstance(logger, SafeLogger):
            logger = SafeLogger(logger)  # a failing logger must not stop training
        self.config, self.family, self.logger = config, family, logger
        self.target_policy = target_policy
        self.data = validate_dataset(data, family).to(config.device)
        self.train_data, self.valid_data = split_tasks(self.data, config.data.num_validation)
        self.run_dir = Path(run_dir)
        self.checkpoint_path = self.run_dir / "checkpoint.pt"
        self.device = torch.device(config.device)
        s_dim, a_dim, z_dim = family.state_dim, family.action_dim, config.model.z_dim
        with torch.random.fork_rng(devices=[]):  # initial weights depend on the seed alone
            torch.manual_seed(config.seed)
            self.model = BAMDPModel(s_dim, a_dim, config.model, family.angle_dims)
            self.model = self.model.to(self.device)
            self.penalty = PenaltyModel(s_dim, a_dim, z_dim, config.penalty.hidden).to(self.device)
            self.ratio = DensityRatioModel(
                s_dim, a_dim, z_dim, config.ratio.hidden, tuple(config.ratio.clamp)
            ).to(self.device)
        self.state_bound = offline_state_bound(self.data, config.penalty.state_bound_factor)
        self.task_loc = self.task_log_var = None
        self.prior_loc = self.prior_log_var = None
        self.prior_mixture: GaussianMixture | None = None  # β⁰ with belief.prior=vamp
        self.h_min = self.kappa = None
        self.ratio_weight: torch.Tensor | None = None  # ŵ on the offline data, α = 1
        self.policy_state: dict | None = None
        self.last_simulated: TensorDictBase | None = None  # for hooks (figures)
        self.last_evaluation: EvalResult | None = None
        self.results: dict[str, Any] = {"iterations": {}, "phases": {}}
        self.completed = 0
        self._ops: dict[str, list[Callable]] = {point: [] for point in HOOK_POINTS}
        self._planner: SACPlanner | None = None
        self.phases = self._plan()

    # -- hooks -------------------------------------------------------------------------------
    def register_op(self, dest: str, op: Callable[[JointTrainer, Phase], Any]) -> None:
        """Attaches ``op(trainer, phase)`` to the hook point ``dest`` (one of :data:`HOOK_POINTS`)."""
        if dest not in self._ops:
            raise ValueError(f"hook point {dest!r} is unknown; expected one of {HOOK_POINTS}")
        self._ops[dest].append(op)

    def _call(self, dest: str, phase: Phase) -> None:
        for op in self._ops[dest]:
            op(self, phase)

    # -- the plan ---------------------------------------------------------------------------
    def _plan(self) -> list[Phase]:
        cfg = self.config
        phases = []
        if cfg.bounds.random or cfg.bounds.oracle:
            phases.append(Phase("bounds", 0, self._bounds))
        for it in range(1, cfg.joint.outer_iterations + 1):
            if it == 1:
                phases.append(Phase("it1/vae", 1, lambda: self._fit_vae("it1/vae", None)))
            else:
                for j in range(cfg.joint.iw_iterations):
                    prefix = f"it{it}/iw{j}"
                    phases.append(Phase(f"{prefix}/ratio", it, lambda p=prefix: self._fit_ratio(p)))
                    phases.append(
                        Phase(f"{prefix}/vae", it, lambda p=prefix: self._fit_vae(f"{p}/vae", True))
                    )
            if self.target_policy is not None:
                continue
            phases.append(Phase(f"it{it}/penalty", it, lambda it=it: self._fit_penalty(it)))
            phases.append(Phase(f"it{it}/planning", it, lambda it=it: self._plan_policy(it)))
            phases.append(Phase(f"it{it}/evaluation", it, lambda it=it: self._evaluate(it)))
        return phases

    # -- running -----------------------------------------------------------------------------
    def train(self) -> dict[str, Any]:
        """Runs (or resumes) every phase and returns the results dict."""
        ensure_writable_dir(self.run_dir)  # fail now, not at the first checkpoint
        if self.checkpoint_path.exists():
            self.load_state_dict(load_checkpoint(self.checkpoint_path))
        for index, phase in enumerate(self.phases):
            if index < self.completed:
                continue
            torch.manual_seed(self._phase_seed(index))
            self._call("pre_phase", phase)
            start = time.perf_counter()
            phase.run()
            seconds = time.perf_counter() - start
            record = self.results["phases"].setdefault(phase.name, {})
            record["seconds"] = round(seconds, 2)
            record["peak_rss_mb"] = round(_peak_rss_mb(), 1)  # of the process, so far
            self._log_scalar(f"{phase.name}/seconds", seconds)
            self.completed = index + 1
            self._call("post_phase", phase)
            save_checkpoint(self.state_dict(), self.checkpoint_path)
            self._call("on_checkpoint", phase)
        self._summarise()
        self._call("post_train", self.phases[-1])
        return self.results

    def _phase_seed(self, index: int) -> int:
        return self.config.seed * 1_000_003 + 7919 * (index + 1)

    # -- phases ------------------------------------------------------------------------------
    def _fit_vae(self, name: str, weighted: bool | None) -> None:
        cfg = self.config
        train, valid = self.train_data, self.valid_data
        if weighted:
            weight = self._ratio_on_offline().pow(cfg.joint.alpha)
            nv = cfg.data.num_validation
            train = train.clone(False).set("weight", weight[nv:])
            valid = valid.clone(False).set("weight", weight[:nv])
        result = fit_vae(
            self.model,
            train,
            valid,
            cfg.vae_fit,
            cfg.joint.kl_weight,
            logger=self.logger,
            progress=cfg.progress,
            name=name,
        )
        self._record_fit(name, result)
        self._encode_tasks()
        self._call("post_model_fit", self._current_phase(name))

    def _fit_ratio(self, prefix: str) -> None:
        cfg = self.config
        self._update_kappa(f"{prefix}/kappa")
        simulated = collect_simulated_occupancy(
            self.family,
            self.model,
            self.task_loc,
            self.task_log_var,
            self._belief(),
            self._policy(),
            num_transitions=cfg.data.num_transitions,
            gamma=cfg.sac.gamma,
            oversample=cfg.ratio.oversample,
            state_bound=self.state_bound,
            seed=int(torch.randint(2**31 - 1, ())),
        )
        pairs = TensorDict(
            offline=self._ratio_inputs(self.data),
            simulated=simulated.select("observation", "action", "z", "task_loc"),
            batch_size=self.data.batch_size[:1],
        )
        if not getattr(self.ratio, "_normalization_fitted", False):
            self._fit_input_norm(self.ratio.net, pairs["offline"], self.ratio.in_keys)
            self.ratio._normalization_fitted = True
        nv = cfg.data.num_validation
        fitter = EarlyStoppedFitter(
            self.ratio,
            DensityRatioLoss(self.ratio),
            cfg.ratio.fit,
            name=f"{prefix}/ratio",
            logger=self.logger,
            progress=cfg.progress,
        )
        result = fitter.fit(pairs[nv:], pairs[:nv])
        self._record_fit(f"{prefix}/ratio", result)
        self.ratio_weight = self._ratio_on_offline()
        self.last_simulated = simulated
        self._call("post_ratio_fit", self._current_phase(f"{prefix}/ratio"))

    def _fit_penalty(self, iteration: int) -> None:
        cfg = self.config
        self.prior_loc, self.prior_log_var, self.prior_mixture = self._fit_prior(
            f"it{iteration}/prior"
        )
        data = self.data.clone(False)
        data["task_loc"] = self.task_loc.unsqueeze(1).expand(*data.batch_size, -1)
        data["task_log_var"] = self.task_log_var.unsqueeze(1).expand(*data.batch_size, -1)
        if not getattr(self.penalty, "_normalization_fitted", False):
            inputs = data.select("observation", "action", "task_loc", "task_log_var")
            inputs["z"] = data["task_loc"]
            self._fit_input_norm(self.penalty.net, inputs, self.penalty.in_keys)
            self.penalty._normalization_fitted = True
        self.model.requires_grad_(False)
        try:
            fitter = EarlyStoppedFitter(
                self.penalty,
                PenaltyLoss(self.penalty, self.model),
                cfg.penalty.fit,
                name=f"it{iteration}/penalty",
                logger=self.logger,
                progress=cfg.progress,
            )
            nv = cfg.data.num_validation
            result = fitter.fit(data[nv:], data[:nv])
        finally:
            self.model.requires_grad_(True)
        self._record_fit(f"it{iteration}/penalty", result)
        self._update_kappa(f"it{iteration}/kappa")
        self.results["iterations"].setdefault(str(iteration), {})["kappa"] = self.kappa
        self._call("post_penalty_fit", self._current_phase(f"it{iteration}/penalty"))

    def _plan_policy(self, iteration: int) -> None:
        cfg = self.config
        init = self.policy_state if cfg.joint.warm_start_policy else None
        planner = self._make_planner(init, seed=int(torch.randint(2**31 - 1, ())))
        stats = planner.train(progress=cfg.progress)
        name = f"it{iteration}/planning"
        self.results["phases"].setdefault(name, {})["bf16"] = planner.bf16
        _check_divergence(name, planner.env.divergence_counts(), stats, self.results)
        policy_state = planner.policy_state()
        bad = [key for key, value in policy_state.items() if not torch.isfinite(value).all()]
        if bad:
            raise FloatingPointError(
                f"{name}: SAC diverged; non-finite parameters {bad[:3]} after "
                f"{int(stats['transitions'])} transitions (losses: actor {stats['loss_actor']}, "
                f"critic {stats['loss_qvalue']})"
            )
        self.policy_state = policy_state
        self.results["iterations"].setdefault(str(iteration), {})["planning"] = {
            k: float(v) for k, v in stats.items()
        }
        self._call("post_planning", self._current_phase(f"it{iteration}/planning"))

    def _evaluate(self, iteration: int) -> None:
        result = self._evaluate_policy(self._policy(), self._belief())
        bad = (~torch.isfinite(result.per_task)).nonzero().flatten().tolist()
        if bad:
            raise FloatingPointError(
                f"it{iteration}/evaluation: the real return is not finite on "
                f"{len(bad)} of {result.per_task.numel()} tasks (first: task {bad[0]})"
            )
        self.last_evaluation = result
        entry = self.results["iterations"].setdefault(str(iteration), {})
        entry["eval"] = result.summary()
        self._log_scalar(f"it{iteration}/eval/return", result.mean)
        self._call("post_evaluation", self._current_phase(f"it{iteration}/evaluation"))

    def _bounds(self) -> None:
        cfg = self.config
        oracle = None
        if cfg.bounds.oracle:
            oracle = dataclasses.replace(
                cfg.sac, total_transitions=cfg.bounds.oracle_transitions, device=str(self.device)
            )
        self.results["bounds"] = evaluate_bounds(
            self.family,
            self._eval_kwargs(),
            random=cfg.bounds.random,
            oracle_sac=oracle,
            progress=cfg.progress,
            device=self.device,
        )

    # -- pieces ------------------------------------------------------------------------------
    def _eval_kwargs(self) -> dict[str, Any]:
        return eval_kwargs(self.config, self.device)

    def _evaluate_policy(self, policy, belief) -> EvalResult:
        return evaluate_in_real_bamdp(
            self.family, policy, belief, keep_rollout=True, **self._eval_kwargs()
        )

    def _current_phase(self, name: str) -> Phase:
        return next((p for p in self.phases if p.name == name), Phase(name, 0, lambda: None))

    @torch.no_grad()
    def _encode_tasks(self) -> None:
        self.task_loc, self.task_log_var = self.model.encode(self.data)
        self.h_min = float(min_nll(self.model, self.data, self.task_loc))

    def _update_kappa(self, name: str) -> None:
        """κ̃ from the (importance-weighted, α = 1) per-transition model loss and h̃_min."""
        loss = model_nll(
            self.model, self.data, self.task_loc, self.task_log_var, weight=self.ratio_weight
        )
        self.kappa = kappa(loss, self.h_min, self.config.penalty.c, self.config.sac.gamma)
        self._log_scalar(name, self.kappa)
        self._log_scalar(f"{name}_model_loss", float(loss))
        self._log_scalar(f"{name}_h_min", self.h_min)

    def _ratio_inputs(self, data: TensorDictBase) -> TensorDict:
        loc = self.task_loc.unsqueeze(1).expand(*data.batch_size, -1)
        return TensorDict(
            observation=data["observation"],
            action=data["action"],
            z=loc,
            task_loc=loc,
            batch_size=data.batch_size,
        )

    @torch.no_grad()
    def _ratio_on_offline(self) -> torch.Tensor:
        """ŵ(s, a, z = μ_m, μ_m) on every offline transition ``[M, N]``."""
        inputs = self._ratio_inputs(self.data)
        return self.ratio(inputs)[self.ratio.out_keys[0]].squeeze(-1)

    @staticmethod
    @torch.no_grad()
    def _fit_input_norm(net, inputs: TensorDictBase, keys) -> None:
        net.input_norm.fit(torch.cat([inputs[k] for k in keys], -1))

    def _belief(self):
        """The online belief; before the first penalty phase (policy evaluation has none)
        its prior β⁰ is fitted to the current encodings."""
        prior = (self.prior_loc, self.prior_log_var, self.prior_mixture)
        if self.prior_loc is None:
            prior = self._fit_prior()
        loc, log_var, mixture = prior
        return make_belief(
            self.config.belief, self.model.decoder, loc, log_var, self.family.horizon, mixture
        )

    def _fit_prior(
        self, name: str | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, GaussianMixture | None]:
        """β⁰ of the current encodings: ``(loc, log_var, None)``, the Gaussian fit of the
        aggregate posterior; or with ``belief.prior=vamp``, ``(loc, log_var, mixture)``: the
        VampPrior (its fit recorded as phase ``name``) and its moment-matched Gaussian."""
        cfg = self.config
        if cfg.belief.prior == "gaussian":
            return (*aggregate_posterior_gaussian(self.task_loc, self.task_log_var), None)
        mixture, result = fit_vamp_prior(
            self.model.encoder,
            self.data,
            self.task_loc,
            self.task_log_var,
            num_components=cfg.belief.pseudo_inputs,
            set_size=cfg.belief.pseudo_input_size,
            num_validation=cfg.data.num_validation,
            config=cfg.belief.prior_fit,
            seed=cfg.seed,
        )
        if name is not None:
            self._record_fit(name, result)
        return (*mixture.moments(), mixture)

    def _make_planner(self, init_state: dict | None, seed: int) -> SACPlanner:
        cfg = self.config
        sac = dataclasses.replace(cfg.sac, seed=seed, device=str(self.device))
        env = SimulationBAMDPEnv(
            self.family,
            self.model,
            self.task_loc,
            self.task_log_var,
            self._belief(),
            batch_size=[sac.num_envs or 1],
            state_bound=self.state_bound,
            penalty=self.penalty,
            penalty_coef=self.kappa,
            divergence_reward=cfg.penalty.divergence_reward,
            device=self.device,
        )
        planner = SACPlanner(env, sac, obs_keys=POLICY_OBS_KEYS, logger=self.logger)
        if init_state is not None:
            planner.load_policy_state(init_state)
        self._planner = planner
        return planner

    def _policy(self):
        """The target policy, or the current planned policy (a fresh planner's network,
        loaded from the last planning)."""
        if self.target_policy is not None:
            return self.target_policy
        if self.policy_state is None:
            raise RuntimeError("no policy has been planned yet")
        planner = self._planner
        if planner is None:  # resumed run: build one without touching the phase's RNG stream
            with torch.random.fork_rng(devices=[]):
                planner = self._make_planner(self.policy_state, seed=0)
        planner.load_policy_state(self.policy_state)
        return planner.policy

    def _record_fit(self, name: str, result: FitResult) -> None:
        self.results["phases"].setdefault(name, {}).update(
            best_epoch=result.best_epoch,
            epochs=result.epochs,
            best_valid_loss=result.best_valid_loss,
            initial_valid_loss=result.initial_valid_loss,
            fit_seconds=round(result.seconds, 2),
        )
        self.results.setdefault("curves", {})[name] = result.history

    def _log_scalar(self, name: str, value: float) -> None:
        if self.logger is not None:
            self.logger.log_scalar(name, float(value), step=self.completed)

    def _summarise(self) -> None:
        iterations = self.results["iterations"]
        if "1" in iterations and "eval" in iterations["1"]:
            self.results["two_stage_return"] = iterations["1"]["eval"]["mean"]
        last = str(self.config.joint.outer_iterations)
        if last != "1" and last in iterations and "eval" in iterations[last]:
            self.results["joint_return"] = iterations[last]["eval"]["mean"]
            first = torch.tensor(iterations["1"]["eval"]["per_task"])
            final = torch.tensor(iterations[last]["eval"]["per_task"])
            diff = final - first
            self.results["paired_difference"] = {
                "mean": float(diff.mean()),
                "stderr": float(diff.std() / len(diff) ** 0.5),
            }
        self.results["total_seconds"] = round(
            sum(p.get("seconds", 0.0) for p in self.results["phases"].values()), 1
        )
        with open(self.run_dir / "results.json", "w") as f:
            json.dump(self.results, f, indent=2)

    # -- checkpoints -------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs (small: model weights, encodings, results)."""
        return {
            "completed": self.completed,
            "phase_names": [p.name for p in self.phases],
            "model": self.model.state_dict(),
            "penalty": self.penalty.state_dict(),
            "ratio": self.ratio.state_dict(),
            "normalization_fitted": {
                "model": getattr(self.model, "_normalization_fitted", False),
                "penalty": getattr(self.penalty, "_normalization_fitted", False),
                "ratio": getattr(self.ratio, "_normalization_fitted", False),
            },
            "task_loc": self.task_loc,
            "task_log_var": self.task_log_var,
            "prior_loc": self.prior_loc,
            "prior_log_var": self.prior_log_var,
            "prior_mixture": None if self.prior_mixture is None else self.prior_mixture.state(),
            "h_min": self.h_min,
            "kappa": self.kappa,
            "ratio_weight": self.ratio_weight,
            "policy_state": self.policy_state,
            "results": self.results,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        names = [p.name for p in self.phases]
        if state["phase_names"] != names:
            raise ValueError(
                "the checkpoint was written by a run with other phases "
                f"({state['phase_names'][:3]}...); use another run_dir or overwrite=true"
            )
        self.completed = state["completed"]
        self.model.load_state_dict(state["model"])
        self.penalty.load_state_dict(state["penalty"])
        self.ratio.load_state_dict(state["ratio"])
        for name, flag in state["normalization_fitted"].items():
            getattr(self, name)._normalization_fitted = flag
        for key in ("task_loc", "task_log_var", "prior_loc", "prior_log_var", "ratio_weight"):
            setattr(self, key, state[key])
        mixture = state.get("prior_mixture")  # absent from checkpoints of gaussian-prior runs
        self.prior_mixture = None if mixture is None else GaussianMixture(**mixture)
        self.h_min, self.kappa = state["h_min"], state["kappa"]
        self.policy_state, self.results = state["policy_state"], state["results"]


def _check_divergence(
    name: str, counts: dict[str, int], stats: dict[str, float], results: dict[str, Any]
) -> None:
    """Records a planning phase's diverged simulated steps (SPEC §5 handles them: clipped,
    ended, punished) and warns, naming the phase, when model predictions were not finite."""
    results["phases"].setdefault(name, {}).update(
        diverged_steps=counts["diverged"], non_finite_steps=counts["non_finite"]
    )
    if counts["non_finite"]:
        warnings.warn(
            f"{name}: {counts['non_finite']} simulated steps (of {int(stats['transitions'])} "
            "transitions) had non-finite model predictions; each ended its episode as a "
            "divergence (SPEC §5)",
            RuntimeWarning,
            stacklevel=2,
        )


def _peak_rss_mb() -> float:
    """Peak resident memory of this process so far (MB; Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
