"""The offline data as the planner sees it: every offline state with the online belief of its
episode's prefix, as starts of rollouts branched from the data (``sim.start=offline``) and as
real transitions in SAC's batch (``sac.real_ratio``; docs/concepts.md, "A model that knows
where it is wrong").

The belief at step ``t`` of an offline episode is what the run's online updater gives after
the episode's first ``t`` transitions: the augmented state the planned policy would be in had
it been there. An episode ends at ``("next", "done")``; the next one starts from the prior.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase

from iwvi.data.validate import OfflineKeys
from iwvi.models.belief import BeliefUpdater
from iwvi.tasks.base import TaskFamily

__all__ = ["OfflineStarts", "offline_starts", "offline_transitions", "prefix_beliefs"]

SUMMARY_KEYS = ("loc", "log_var")
"""The belief entries the policy reads (``("belief", "loc" | "log_var")``)."""


@torch.no_grad()
def prefix_beliefs(belief: BeliefUpdater, data: TensorDictBase, full: bool = False) -> TensorDict:
    """The online belief before and after every transition of ``[M, N]`` offline data.

    All ``M`` tasks step together, one batched belief update per step.

    Args:
        belief: the online updater.
        data: ``[M, N]`` offline data.
        full: keep the updater's whole state before each transition (what a rollout started
            there continues from), not only its ``loc`` and ``log_var``.

    Returns:
        ``[M, N]`` with ``("belief", ...)`` before transition ``t`` (the prior at an episode's
        first step) and ``("next", "belief", "loc" | "log_var")`` after it.

    Example:
        >>> from iwvi.data import collect_offline_dataset
        >>> from iwvi.models import BAMDPModel
        >>> from iwvi.models.belief import GridBelief
        >>> from iwvi.tasks import ViscousPendulum
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=3, num_transitions=5)
        >>> belief = GridBelief(BAMDPModel(2, 1).decoder, torch.zeros(1), torch.zeros(1), 16)
        >>> beliefs = prefix_beliefs(belief, data)
        >>> beliefs["belief", "loc"].shape, bool((beliefs["belief", "loc"][:, 0] == 0).all())
        (torch.Size([3, 5, 1]), True)
        >>> torch.equal(beliefs["belief", "loc"][:, 1:], beliefs["next", "belief", "loc"][:, :-1])
        True
    """
    num_tasks, num_steps = data.batch_size
    observation = data.get(OfflineKeys.observation)
    action = data.get(OfflineKeys.action)
    next_observation = data.get(OfflineKeys.next_observation)
    done = data.get(OfflineKeys.done).reshape(num_tasks, num_steps, 1)
    prior = belief.init_state([num_tasks])
    current = prior
    before, after = [], []
    for t in range(num_steps):  # the filter is sequential in t; every task is one batch
        before.append(current if full else current.select(*SUMMARY_KEYS))
        updated = belief.update(current, observation[:, t], action[:, t], next_observation[:, t])
        after.append(updated.select(*SUMMARY_KEYS))
        current = torch.where(done[:, t], prior, updated)
    return TensorDict(
        {"belief": torch.stack(before, 1), ("next", "belief"): torch.stack(after, 1)},
        batch_size=[num_tasks, num_steps],
        device=data.device,
    )


@dataclass(frozen=True)
class OfflineStarts:
    """Where rollouts branched from the data start: ``P`` offline states, the task each was
    collected in and the online belief of its episode's prefix (the updater's whole state).

    Example:
        >>> starts = OfflineStarts(torch.zeros(6, 2), torch.arange(6) % 3,
        ...     TensorDict(loc=torch.zeros(6, 1), batch_size=[6]))
        >>> len(starts)
        6
    """

    observation: torch.Tensor
    task_index: torch.Tensor
    belief: TensorDictBase

    def __post_init__(self) -> None:
        count = self.observation.shape[0]
        if self.observation.dim() != 2 or self.task_index.shape != (count,):
            raise ValueError(
                f"observation {tuple(self.observation.shape)} and task_index "
                f"{tuple(self.task_index.shape)} must be [P, state_dim] and [P]"
            )
        if self.belief.batch_size != torch.Size([count]):
            raise ValueError(
                f"belief has batch {tuple(self.belief.batch_size)}; expected [{count}]"
            )

    def __len__(self) -> int:
        return self.observation.shape[0]

    def to(self, device: torch.device | str) -> OfflineStarts:
        return OfflineStarts(
            self.observation.to(device), self.task_index.to(device), self.belief.to(device)
        )


def offline_starts(belief: BeliefUpdater, data: TensorDictBase) -> OfflineStarts:
    """Every state of ``[M, N]`` offline data (task ``m`` = row ``m``) with its prefix belief.

    Example:
        >>> from iwvi.data import collect_offline_dataset
        >>> from iwvi.models import BAMDPModel
        >>> from iwvi.models.belief import GridBelief
        >>> from iwvi.tasks import ViscousPendulum
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=3, num_transitions=5)
        >>> belief = GridBelief(BAMDPModel(2, 1).decoder, torch.zeros(1), torch.zeros(1), 16)
        >>> starts = offline_starts(belief, data)
        >>> len(starts), starts.task_index[:6].tolist()
        (15, [0, 0, 0, 0, 0, 1])
    """
    num_tasks, num_steps = data.batch_size
    beliefs = prefix_beliefs(belief, data, full=True)
    task = torch.arange(num_tasks, device=data.device).repeat_interleave(num_steps)
    return OfflineStarts(
        data.get(OfflineKeys.observation).reshape(num_tasks * num_steps, -1),
        task,
        beliefs.get("belief").reshape(-1),
    )


def offline_transitions(
    family: TaskFamily, data: TensorDictBase, beliefs: TensorDictBase
) -> TensorDict:
    """``[M, N]`` offline data as ``[M · N]`` transitions in the planner's replay layout: the
    state and its prefix belief before and after each step, the action, the family's known
    reward of the transition (real data pays no penalty), ``("next", "done")`` at an
    episode's end and ``("next", "terminated")`` false (an episode's end is a truncation, so
    the critic's target bootstraps there).

    Example:
        >>> from iwvi.data import collect_offline_dataset
        >>> from iwvi.models import BAMDPModel
        >>> from iwvi.models.belief import GridBelief
        >>> from iwvi.tasks import ViscousPendulum
        >>> family = ViscousPendulum()
        >>> data = collect_offline_dataset(family, num_tasks=3, num_transitions=5)
        >>> belief = GridBelief(BAMDPModel(2, 1).decoder, torch.zeros(1), torch.zeros(1), 16)
        >>> real = offline_transitions(family, data, prefix_beliefs(belief, data))
        >>> real.batch_size, real["next", "belief", "loc"].shape
        (torch.Size([15]), torch.Size([15, 1]))
    """
    if beliefs.batch_size != data.batch_size:
        raise ValueError(
            f"beliefs have batch {tuple(beliefs.batch_size)}; expected the data's "
            f"{tuple(data.batch_size)}"
        )
    state = data.get(OfflineKeys.observation)
    action = data.get(OfflineKeys.action)
    next_state = data.get(OfflineKeys.next_observation)
    done = data.get(OfflineKeys.done).reshape(*data.batch_size, 1).bool()
    reward = family.transition_reward(state, action, next_state).unsqueeze(-1)
    flat = TensorDict(
        {
            "observation": state,
            "action": action,
            "belief": beliefs.get("belief").select(*SUMMARY_KEYS),
            ("next", "observation"): next_state,
            ("next", "belief"): beliefs.get(("next", "belief")).select(*SUMMARY_KEYS),
            ("next", "reward"): reward.to(state.dtype),
            ("next", "done"): done,
            ("next", "terminated"): torch.zeros_like(done),
        },
        batch_size=data.batch_size,
        device=data.device,
    )
    return flat.reshape(-1)
