"""Is the penalty's error estimate û large where the model is wrong? (eq. 13; docs/concepts.md,
"The penalty"; docs/results/halfcheetah.md, "Where the penalty is blind").

û(s, a, μ_m) regresses the decoder's −log-likelihood on the offline data, so it can only be
trusted near that data. :func:`planned_penalty_check` measures both, minus h̃_min, at three
sets of pairs ``(s, a)`` of each offline task ``m``:

- ``offline``: the task's offline transitions (where û was fitted);
- ``real``: the planned policy's transitions in the task's real MDP (true parameters);
- ``simulated``: the pairs the policy visits in the model's own rollout (``z = μ_m``), each
  scored against the *real* next state from that ``(s, a)``: the model's one-step error
  exactly where the planner reads the penalty.

A penalty that guards the planner makes û high wherever that true error is high; one that
extrapolates flat off the data leaves the simulated pairs' true error unpaid.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import ExplorationType, TransformedEnv, set_exploration_type

from iwvi.envs.bamdp import LearnedBAMDP, SimulatedReward
from iwvi.envs.belief_transform import BeliefTransform
from iwvi.evaluation.metrics import spearman
from iwvi.evaluation.prediction import mean_latent_env
from iwvi.objectives.penalty import transition_nll
from iwvi.tasks.env import TaskFamilyEnv

__all__ = ["PenaltyCheck", "planned_penalty_check", "task_inputs"]

PLACES = ("offline", "real", "simulated")
"""The three sets of pairs ``(s, a)`` a :class:`PenaltyCheck` scores."""
_TASK_INPUTS = {"observation", "action", "z", "task_loc", "task_log_var"}


@dataclass
class PenaltyCheck:
    """The model's true NLL and û at each place of :data:`PLACES`, both minus h̃_min.

    ``nll[place]`` and ``u[place]`` are ``[M, N]`` (offline) or ``[M, T]`` (the policy's
    steps), scored at the pairs ``pairs[place]`` (``observation``, ``action``);
    ``step_error`` is ``‖ŝ' − s'‖`` of each simulated step ``[M, T]``; ``paid`` and
    ``charge`` are what the planner's reward (:class:`~iwvi.envs.SimulatedReward`) charged
    each simulated step ``[M, T]``: its whole cost, and the ratio charge within it.
    """

    nll: dict[str, torch.Tensor]
    u: dict[str, torch.Tensor]
    pairs: dict[str, TensorDictBase]
    step_error: torch.Tensor
    paid: torch.Tensor
    charge: torch.Tensor
    kappa: float
    h_min: float
    shift: float
    gamma: float

    def _discounted(self, per_step: torch.Tensor) -> float:
        discount = self.gamma ** torch.arange(per_step.shape[-1], dtype=per_step.dtype)
        return float((per_step * discount.to(per_step.device)).sum(-1).mean())

    def summary(self) -> dict[str, float]:
        """JSON-ready: per place the mean and median of NLL − h̃_min and û − h̃_min, their
        Spearman ρ and the share of pairs whose NLL is above the offline data's 99th
        percentile; the simulated steps' mean one-step error; and, over the simulated
        trajectories (discounted, mean over tasks), the penalty the planner pays (its reward's
        whole cost there: κ̃·(û − shift) and any ratio charge), against the one it would pay
        were û the true NLL, κ̃·(NLL − shift) plus the same charge."""
        out: dict[str, float] = {}
        top = torch.quantile(self.nll["offline"].flatten().float(), 0.99)
        for place in PLACES:
            nll, u = self.nll[place].flatten().float(), self.u[place].flatten().float()
            out[f"{place}/nll_mean"] = float(nll.mean())
            out[f"{place}/nll_median"] = float(nll.median())
            out[f"{place}/u_mean"] = float(u.mean())
            out[f"{place}/u_median"] = float(u.median())
            out[f"{place}/spearman"] = spearman(u, nll)
            out[f"{place}/share_above_offline_p99"] = float((nll > top).float().mean())
        out["simulated/step_error_mean"] = float(self.step_error.mean())
        offset = self.h_min - self.shift  # the tensors hold values minus h̃_min
        out["simulated/penalty_paid"] = self._discounted(self.paid)
        out["simulated/ratio_charge_paid"] = self._discounted(self.charge)
        out["simulated/penalty_at_true_nll"] = self.kappa * self._discounted(
            self.nll["simulated"] + offset
        ) + self._discounted(self.charge)
        return out


def task_inputs(
    state: torch.Tensor, action: torch.Tensor, loc: torch.Tensor, log_var: torch.Tensor
) -> TensorDict:
    """û's (and ŵ's) inputs for pairs ``[M, N, ·]`` of task ``m`` with ``z = μ_m``."""
    z = loc.unsqueeze(1).expand(*state.shape[:-1], -1)
    var = log_var.unsqueeze(1).expand_as(z)
    fields = {"observation": state, "action": action, "z": z, "task_loc": z, "task_log_var": var}
    return TensorDict(fields, batch_size=state.shape[:-1])


@torch.no_grad()
def planned_penalty_check(
    bamdp: LearnedBAMDP,
    reward: SimulatedReward,
    h_min: float,
    task_params: torch.Tensor,
    policy: TensorDictModuleBase,
    data: TensorDictBase,
    gamma: float = 0.99,
    seed: int = 0,
) -> PenaltyCheck:
    """Scores the model's true one-step NLL and the penalty ``û`` where a planned policy goes.

    Args:
        bamdp: the learned BAMDP the policy was planned in (its ``task_loc`` are the offline
            tasks' encodings, one per task of ``data``).
        reward: the planner's reward (:meth:`~iwvi.trainers.RunContext.simulated_reward`):
            its û (``reward.penalty``, reading ``observation``, ``action``, ``z``,
            ``task_loc``, ``task_log_var``: ``penalty.conditioning="task"``) is scored
            against the true NLL, its κ̃ and shift give the penalty at the true NLL, and
            its cost at each simulated step is the penalty paid.
        h_min: h̃_min of the run; every NLL and û is reported minus it.
        task_params: the tasks' true parameters ``[M, param_dim]`` (an analysis: the learner
            never reads them).
        policy: the planned, belief-conditioned policy (run deterministic).
        data: the offline dataset ``[M, N]``.
        gamma: discount of the penalty sums.
        seed: seeds both envs.

    Example:
        >>> from torchrl.envs.utils import RandomPolicy
        >>> from iwvi.data import collect_offline_dataset
        >>> from iwvi.models import BAMDPModel
        >>> from iwvi.models.conditioned import PenaltyModel
        >>> from iwvi.models.belief import GridBelief
        >>> from iwvi.tasks import ViscousPendulum
        >>> family, model = ViscousPendulum(), BAMDPModel(2, 1)
        >>> data = collect_offline_dataset(family, num_tasks=3, num_transitions=10)
        >>> belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1))
        >>> bamdp = LearnedBAMDP(family, model, torch.zeros(3, 1), torch.zeros(3, 1), belief)
        >>> policy = RandomPolicy(TaskFamilyEnv(family, batch_size=[3]).action_spec)
        >>> reward = SimulatedReward(PenaltyModel(2, 1, 1), coef=0.01)
        >>> check = planned_penalty_check(bamdp, reward, -5.0, data["task_params"][:, 0],
        ...     policy, data)
        >>> check.nll["simulated"].shape, round(check.summary()["offline/spearman"], 1) <= 1.0
        (torch.Size([3, 200]), True)
    """
    family, num_tasks, penalty = bamdp.family, bamdp.num_tasks, reward.penalty
    if penalty is None:
        raise ValueError("reward has no penalty û to check; pass the planner's penalised reward")
    unread = set(penalty.in_keys) - _TASK_INPUTS
    if unread:
        raise ValueError(
            f"penalty reads {sorted(map(str, unread))}; planned_penalty_check scores a task-"
            f"conditioned û (in_keys within {sorted(_TASK_INPUTS)})"
        )
    if data.batch_size[0] != num_tasks or task_params.shape[0] != num_tasks:
        raise ValueError(
            f"data has {data.batch_size[0]} tasks and task_params {task_params.shape[0]}; "
            f"the BAMDP has {num_tasks}"
        )
    loc, log_var = bamdp.task_loc, bamdp.task_log_var
    out_key = penalty.out_keys[0]

    def scored(pairs: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        nll = transition_nll(bamdp.model, pairs, loc)
        inputs = task_inputs(pairs["observation"], pairs["action"], loc, log_var)
        return nll - h_min, penalty(inputs)[out_key].squeeze(-1) - h_min

    with torch.random.fork_rng(devices=[]), set_exploration_type(ExplorationType.DETERMINISTIC):
        torch.manual_seed(seed)
        real_env = TaskFamilyEnv(
            family, batch_size=[num_tasks], device=loc.device, params=task_params
        )
        real_env = TransformedEnv(real_env, BeliefTransform(bamdp.belief))
        sim_env = mean_latent_env(bamdp, 1)
        real_env.set_seed(seed)
        sim_env.set_seed(seed)
        start = real_env.reset()
        real = real_env.rollout(
            family.horizon, policy, tensordict=start, auto_reset=False, break_when_any_done=False
        )
        sim_start = sim_env.reset()
        sim_start["observation"] = start["observation"].clone()
        sim = sim_env.rollout(
            family.horizon,
            policy,
            tensordict=sim_start,
            auto_reset=False,
            break_when_any_done=False,
        )
    real["action"] = family.clip_action(real["action"])
    state, action = sim["observation"], family.clip_action(sim["action"])
    params = task_params.unsqueeze(1).expand(*state.shape[:-1], -1)
    one_step = TensorDict(observation=state, action=action, batch_size=state.shape[:-1])
    one_step["next", "observation"] = family.dynamics(state, action, params)
    places = dict(zip(PLACES, (data, real, one_step), strict=True))
    nll, u = {}, {}
    for place, pairs in places.items():
        nll[place], u[place] = scored(pairs)
    pairs = {place: td.select("observation", "action") for place, td in places.items()}
    step_error = (sim["next", "observation"] - one_step["next", "observation"]).norm(dim=-1)
    steps = sim.exclude("next").set("action", action)
    terms = reward.terms(steps)
    paid, charge = (terms["penalty"] + terms["charge"]).squeeze(-1), terms["charge"].squeeze(-1)
    return PenaltyCheck(
        nll,
        u,
        pairs,
        step_error,
        paid,
        charge,
        float(reward.coef),
        float(h_min),
        float(reward.shift),
        gamma,
    )
