"""The learned BAMDP's pieces, in one object: what every simulation of it shares (the task
family, the fitted model, the tasks' encodings, the online belief, the state bound), and
what the planner's reward adds to it (the penalty, the ratio charge and the divergence
rule)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from iwvi.models.bamdp import BAMDPModel
from iwvi.models.belief import BeliefUpdater
from iwvi.tasks.base import TaskFamily

__all__ = ["DIVERGENCE_MODES", "LearnedBAMDP", "SimulatedReward"]

DIVERGENCE_MODES = ("set", "add")
"""What a diverging step pays: the divergence reward itself, or its reward plus it."""


@dataclass(frozen=True)
class LearnedBAMDP:
    """The learned BAMDP: the family (spaces, known reward, initial law, horizon), the fitted
    model (its decoder is the dynamics), the encodings ``(μ_m, log σ²_m)`` ``[M, z_dim]`` of
    the offline tasks, the online belief and the per-dimension bound of simulated states
    (2× the largest offline ``|s|``; ``None`` turns the divergence rule off).

    Example:
        >>> from iwvi.models import BAMDPModel
        >>> from iwvi.models.belief import GridBelief
        >>> from iwvi.tasks import ViscousPendulum
        >>> model = BAMDPModel(2, 1)
        >>> belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1), grid_size=8)
        >>> LearnedBAMDP(ViscousPendulum(), model, torch.zeros(5, 1), torch.zeros(5, 1),
        ...     belief).num_tasks
        5
    """

    family: TaskFamily
    model: BAMDPModel
    task_loc: torch.Tensor
    task_log_var: torch.Tensor
    belief: BeliefUpdater
    state_bound: torch.Tensor | None = None

    def __post_init__(self) -> None:
        loc, log_var = self.task_loc, self.task_log_var
        if loc.dim() != 2 or loc.shape != log_var.shape:
            raise ValueError(
                f"task_loc {tuple(loc.shape)} and task_log_var {tuple(log_var.shape)} "
                "must both be [M, z_dim]"
            )
        if loc.shape[-1] != self.model.z_dim:
            raise ValueError(
                f"task_loc has z_dim {loc.shape[-1]}; the model has {self.model.z_dim}"
            )

    @property
    def num_tasks(self) -> int:
        """How many offline tasks the encodings are of."""
        return self.task_loc.shape[0]


@dataclass(frozen=True)
class SimulatedReward:
    """What the planner's simulation pays besides the family's known reward: the one owner of
    every simulated step's payment (planning, the MM test's J, the penalty check).

    A step pays :meth:`cost`: the penalty ``coef · (penalty − shift)`` of a module writing
    ``key`` ``[B, 1]`` (û, with ``coef`` = κ̃; ``None``: none) plus the ratio charge
    ``ratio_coef · max(log ŵ, 0)`` of a module writing ``ratio_key`` (ŵ; ``None``: none). A
    diverging step pays the divergence rule's reward instead (``mode="set"``: its
    ``divergence_reward``; ``"add"``: its reward plus it, the authors' code). With a
    ``cutoff`` module (writing ``cutoff_key``), a step whose value exceeds
    ``cutoff_threshold`` ends the episode and pays ``cutoff_reward`` (:meth:`step_payment`;
    when ``cutoff`` is the penalty module, its value is computed once).

    Example:
        >>> SimulatedReward(coef=1e-3).penalised
        False
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> u = TensorDictModule(lambda s: s.abs(), ["observation"], ["penalty"])
        >>> w = TensorDictModule(lambda s: s.exp(), ["observation"], ["ratio"])
        >>> paid = SimulatedReward(u, coef=2.0, shift=1.0, ratio=w, ratio_coef=0.5)
        >>> td = TensorDict(observation=torch.tensor([[3.0], [-2.0]]), batch_size=[2])
        >>> paid.terms(td)["penalty"].flatten().tolist(), paid.terms(td)["charge"].flatten().tolist()
        ([4.0, 2.0], [1.5, 0.0])
        >>> paid.cost(td).flatten().tolist()
        [5.5, 2.0]
    """

    penalty: TensorDictModuleBase | None = None
    coef: float = 0.0
    shift: float = 0.0
    key: str = "penalty"
    divergence_reward: float = -200.0
    divergence_mode: str = "set"
    ratio: TensorDictModuleBase | None = None
    ratio_coef: float = 0.0
    ratio_key: str = "ratio"
    cutoff: TensorDictModuleBase | None = None
    cutoff_key: str = "signal"
    cutoff_threshold: float = float("inf")
    cutoff_reward: float = 0.0

    def __post_init__(self) -> None:
        if self.divergence_mode not in DIVERGENCE_MODES:
            raise ValueError(
                f"divergence_mode={self.divergence_mode!r}; expected one of {DIVERGENCE_MODES}"
            )
        if self.ratio_coef < 0:
            raise ValueError(f"ratio_coef={self.ratio_coef}; expected >= 0")

    @property
    def charged(self) -> bool:
        """Whether the ratio charge is paid."""
        return self.ratio is not None and self.ratio_coef != 0.0

    @property
    def penalised(self) -> bool:
        """Whether a step pays anything beyond its known reward (penalty or charge)."""
        return (self.penalty is not None and self.coef != 0.0) or self.charged

    @property
    def cuts(self) -> bool:
        """Whether the cut-off can end a step."""
        return self.cutoff is not None

    def _parts(
        self, tensordict: TensorDictBase
    ) -> tuple[torch.Tensor | None, torch.Tensor | None, torch.Tensor | None]:
        """(penalty, charge, the penalty module's value) at the steps of ``tensordict``,
        ``None`` for a term not paid."""
        penalty = charge = value = None
        if self.penalty is not None and self.coef != 0.0:
            value = self.penalty(tensordict.select(*self.penalty.in_keys)).get(self.key)
            penalty = self.coef * (value - self.shift)
        if self.charged:
            weight = self.ratio(tensordict.select(*self.ratio.in_keys)).get(self.ratio_key)
            charge = self.ratio_coef * weight.log().clamp_min(0)
        return penalty, charge, value

    def terms(self, tensordict: TensorDictBase) -> dict[str, torch.Tensor]:
        """The two parts of :meth:`cost` at the steps of ``tensordict`` (``[..., 1]`` each, 0
        where a term is not paid): ``penalty`` = coef · (û − shift) and ``charge`` =
        ratio_coef · max(log ŵ, 0); the modules read their own keys and write nothing into
        ``tensordict``."""
        zero = torch.zeros((*tensordict.batch_size, 1), device=tensordict.device)
        penalty, charge, _ = self._parts(tensordict)
        return {
            "penalty": zero if penalty is None else penalty,
            "charge": zero if charge is None else charge,
        }

    def cost(self, tensordict: TensorDictBase) -> torch.Tensor:
        """What a (non-diverging, not cut) simulated step pays: penalty plus charge,
        ``[..., 1]`` (only the terms paid are computed)."""
        return self.step_payment(tensordict)[0]

    def step_payment(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor | None]:
        """:meth:`cost` and, with a cut-off, which steps it ends (``[..., 1]`` bool; ``None``
        without one): the simulation's step."""
        penalty, charge, value = self._parts(tensordict)
        paid = [part for part in (penalty, charge) if part is not None]
        if not paid:
            cost = torch.zeros((*tensordict.batch_size, 1), device=tensordict.device)
        else:
            cost = paid[0] if len(paid) == 1 else paid[0] + paid[1]
        if self.cutoff is None:
            return cost, None
        if value is None or self.cutoff is not self.penalty or self.cutoff_key != self.key:
            value = self.cutoff(tensordict.select(*self.cutoff.in_keys)).get(self.cutoff_key)
        return cost, value > self.cutoff_threshold
