"""The run state: everything the phases of a run read and write, in one public object."""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from iwvi.data.offline import split_tasks
from iwvi.evaluation.real import EvalResult
from iwvi.models.bamdp import BAMDPModel
from iwvi.models.conditioned import DensityRatioModel, PenaltyModel
from iwvi.models.prior import GaussianMixture
from iwvi.planning.bookkeeping import clone_state

__all__ = ["AGENT_FIELDS", "BeliefPrior", "RunState"]

AGENT_FIELDS = (
    "policy_state",
    "model",
    "penalty",
    "task_loc",
    "task_log_var",
    "prior",
    "h_min",
    "kappa",
    "ratio_weight",
    "signal_calibration",
)
"""What an *agent* is (:meth:`RunState.agent_state`): the planned policy, the model its belief
runs on (decoder and β⁰) and what its objective J is measured with (encodings, û, κ̃, h̃_min,
the ŵ that κ̃ was computed with, and the error signal's calibration)."""


@dataclass
class BeliefPrior:
    """β⁰, the prior of the online belief: a Gaussian ``(loc, log_var)`` and, with the
    VampPrior, the mixture whose moment-matched Gaussian it is."""

    loc: torch.Tensor
    log_var: torch.Tensor
    mixture: GaussianMixture | None = None


@dataclass
class RunState:
    """What a run has learned so far; each phase reads some fields and writes others.

    The phases of ``iwvi.trainers.phases`` say in their docstrings which fields they
    read and write. Hooks receive this object (read it; write only ``results``).
    :meth:`state_dict` holds only tensors, numbers, strings, lists and dicts, so a
    checkpoint loads with ``torch.load(..., weights_only=True)``.

    Example:
        >>> from iwvi.data import collect_offline_dataset
        >>> from iwvi.tasks import ViscousPendulum
        >>> from iwvi.models import BAMDPModel
        >>> from iwvi.models.conditioned import DensityRatioModel, PenaltyModel
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=4, num_transitions=10)
        >>> state = RunState(data, 1, BAMDPModel(2, 1), PenaltyModel(2, 1, 1),
        ...     DensityRatioModel(2, 1, 1), state_bound=torch.full((2,), 10.0))
        >>> state.train_data.batch_size, state.valid_data.batch_size
        (torch.Size([3, 10]), torch.Size([1, 10]))
    """

    data: TensorDictBase
    """the validated ``[M, N]`` offline dataset (first ``num_validation`` tasks validate)"""
    num_validation: int
    """how many leading tasks of ``data`` are validation tasks"""
    model: BAMDPModel
    """the BAMDP model (set encoder q_φ and latent dynamics decoder P̂_θ)"""
    penalty: PenaltyModel
    """û, the learned model-error estimate"""
    ratio: DensityRatioModel
    """ŵ, the density ratio d_sim^π / d_off"""
    state_bound: torch.Tensor
    """per-dimension bound of simulated states (the divergence rule's bound)"""
    target_policy: TensorDictModuleBase | None = None
    """policy evaluation: the fixed policy whose behaviour the model is fitted for"""
    task_loc: torch.Tensor | None = None
    """μ_m of every task ``[M, z]`` (written by every model fit)"""
    task_log_var: torch.Tensor | None = None
    """log σ²_m of every task ``[M, z]``"""
    h_min: float | None = None
    """h̃_min, the smallest per-transition model loss (eq. 13)"""
    prior: BeliefPrior | None = None
    """β⁰ (written by the penalty-and-prior phase)"""
    kappa: float | None = None
    """κ̃, the penalty coefficient (eq. 13)"""
    ratio_weight: torch.Tensor | None = None
    """ŵ on every offline transition ``[M, N]`` (written by every ratio fit)"""
    signal_calibration: dict[str, float] | None = None
    """the error signal's scale, cut-off threshold and cut-off reward (``penalty.signal``,
    ``penalty.cutoff_quantile``; written by the penalty-and-prior phase; ``None``: û alone)"""
    ratio_fits: int = 0
    """how many ratio fits the run has made (``ratio`` is the run's last fit, not part of
    an agent: restoring a kept agent leaves it)"""
    policy_state: dict[str, Any] | None = None
    """the planned policy's networks (and what a warm start needs), written by planning"""
    results: dict[str, Any] = field(default_factory=lambda: {"iterations": {}, "phases": {}})
    """everything that goes to ``results.json``"""
    kept_agent: dict[str, Any] | None = None
    """the agent the current outer iteration started from (:meth:`agent_state`, written by
    each planning phase that keeps its policy): the MM step compares the new agent with it
    and restores it when the new one lowers the bound"""
    last_iteration: int | None = None
    """the last outer iteration this run runs (``joint.stop`` ended the loop); ``None``: all"""
    completed: int = 0
    """how many phases of the run have finished"""
    phase_progress: dict[str, Any] | None = None
    """the running phase's progress, for a resume inside it (``{"phase": name, ...}``; a
    planning phase writes it while it runs, the trainer clears it when the phase ends)"""
    last_simulated: TensorDictBase | None = None
    """the last simulated occupancy data (not checkpointed; for hooks)"""
    last_evaluation: EvalResult | None = None
    """the last real-BAMDP evaluation (not checkpointed; for hooks)"""

    @property
    def train_data(self) -> TensorDictBase:
        """The training tasks of ``data``."""
        return split_tasks(self.data, self.num_validation)[0]

    @property
    def valid_data(self) -> TensorDictBase:
        """The validation tasks of ``data``."""
        return split_tasks(self.data, self.num_validation)[1]

    def iteration(self, index: int) -> dict[str, Any]:
        """The ``results["iterations"]`` entry of outer iteration ``index``."""
        return self.results["iterations"].setdefault(str(index), {})

    def phase_record(self, name: str) -> dict[str, Any]:
        """The ``results["phases"]`` entry of the phase (or fit) ``name``."""
        return self.results["phases"].setdefault(name, {})

    def agent_state(self) -> dict[str, Any]:
        """A copy of the current agent (:data:`AGENT_FIELDS`): tensors, numbers and dicts only.

        :meth:`load_agent_state` puts it back, after which the agent acts exactly as it did
        (same policy, same belief model) and its J is measured in the same model.
        """
        return clone_state(
            {
                "policy_state": self.policy_state,
                "model": self.model.state_dict(),
                "penalty": self.penalty.state_dict(),
                "task_loc": self.task_loc,
                "task_log_var": self.task_log_var,
                **prior_state(self.prior),
                "h_min": self.h_min,
                "kappa": self.kappa,
                "ratio_weight": self.ratio_weight,
                "signal_calibration": self.signal_calibration,
            }
        )

    def load_agent_state(self, agent: dict[str, Any]) -> None:
        """Restores an :meth:`agent_state` in place (the models' weights are copied in)."""
        agent = clone_state(agent)
        self.model.load_state_dict(agent["model"])
        self.penalty.load_state_dict(agent["penalty"])
        self.task_loc, self.task_log_var = agent["task_loc"], agent["task_log_var"]
        self.prior = prior_from_state(agent)
        self.h_min, self.kappa = agent["h_min"], agent["kappa"]
        self.ratio_weight, self.policy_state = agent["ratio_weight"], agent["policy_state"]
        self.signal_calibration = agent.get("signal_calibration")

    def with_agent(self, agent: dict[str, Any]) -> RunState:
        """A view of this run with another agent's pieces (copies of the model and û holding
        ``agent``'s weights; data and results shared), e.g. to measure J in an earlier model."""
        view = dataclasses.replace(
            self, model=copy.deepcopy(self.model), penalty=copy.deepcopy(self.penalty)
        )
        view.load_agent_state(agent)
        return view

    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs (model weights, encodings, results)."""
        return {
            "completed": self.completed,
            "model": self.model.state_dict(),
            "penalty": self.penalty.state_dict(),
            "ratio": self.ratio.state_dict(),
            "task_loc": self.task_loc,
            "task_log_var": self.task_log_var,
            **prior_state(self.prior),
            "h_min": self.h_min,
            "kappa": self.kappa,
            "ratio_weight": self.ratio_weight,
            "ratio_fits": self.ratio_fits,
            "signal_calibration": self.signal_calibration,
            "policy_state": self.policy_state,
            "kept_agent": self.kept_agent,
            "last_iteration": self.last_iteration,
            "phase_progress": self.phase_progress,
            "results": self.results,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores a :meth:`state_dict` in place."""
        self.completed = state["completed"]
        self.model.load_state_dict(state["model"])
        self.penalty.load_state_dict(state["penalty"])
        self.ratio.load_state_dict(state["ratio"])
        self.task_loc, self.task_log_var = state["task_loc"], state["task_log_var"]
        self.prior = prior_from_state(state)
        self.h_min, self.kappa = state["h_min"], state["kappa"]
        self.ratio_weight = state["ratio_weight"]
        self.policy_state, self.results = state["policy_state"], state["results"]
        # absent before penalty.ratio_coef: count the ratio fits the results record
        fits = sum(name.endswith("/ratio") for name in self.results.get("phases", {}))
        self.ratio_fits = state.get("ratio_fits", fits)
        # absent from checkpoints written before the whole-iteration MM test
        self.kept_agent = state.get("kept_agent")
        self.last_iteration = state.get("last_iteration")
        self.phase_progress = state.get("phase_progress")  # absent before mid-phase resumes
        self.signal_calibration = state.get("signal_calibration")


def prior_state(prior: BeliefPrior | None) -> dict[str, Any]:
    """β⁰ as checkpoint entries ``prior_loc``, ``prior_log_var``, ``prior_mixture``."""
    return {
        "prior_loc": None if prior is None else prior.loc,
        "prior_log_var": None if prior is None else prior.log_var,
        "prior_mixture": None if prior is None or prior.mixture is None else prior.mixture.state(),
    }


def prior_from_state(state: dict[str, Any]) -> BeliefPrior | None:
    """The β⁰ of :func:`prior_state`'s entries in ``state`` (``None`` if none was fitted)."""
    if state["prior_loc"] is None:
        return None
    mixture = state["prior_mixture"]
    return BeliefPrior(
        state["prior_loc"],
        state["prior_log_var"],
        None if mixture is None else GaussianMixture(**mixture),
    )
