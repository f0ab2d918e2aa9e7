"""Evaluation in the real BAMDP (the paper's Sect. V-B): fresh tasks, deterministic policy, online belief."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import ExplorationType, TransformedEnv, set_exploration_type

from iwvi.envs.belief_transform import BeliefTransform
from iwvi.tasks.base import TaskFamily
from iwvi.tasks.env import TaskFamilyEnv

__all__ = ["EvalResult", "discounted_returns", "evaluate_in_real_bamdp", "make_evaluation_env"]


@dataclass
class EvalResult:
    """Discounted returns of one policy on the evaluation tasks (paired across policies)."""

    per_task: torch.Tensor
    """discounted return of each task ``[num_tasks]``"""
    task_params: torch.Tensor
    """true parameters of each task ``[num_tasks, param_dim]``"""
    rollout: TensorDictBase | None = None
    """the rollout ``[num_tasks, horizon]`` when kept"""

    @property
    def mean(self) -> float:
        return float(self.per_task.mean())

    @property
    def std(self) -> float:
        return float(self.per_task.std())

    @property
    def stderr(self) -> float:
        return self.std / len(self.per_task) ** 0.5

    def summary(self) -> dict:
        return {
            "mean": self.mean,
            "std": self.std,
            "stderr": self.stderr,
            "per_task": self.per_task.tolist(),
        }


def discounted_returns(reward: torch.Tensor, gamma: float) -> torch.Tensor:
    """``Σ_t γ^t r_t`` along dim 1 of ``[B, T]`` or ``[B, T, 1]`` rewards."""
    reward = reward.squeeze(-1) if reward.dim() == 3 else reward
    discount = gamma ** torch.arange(reward.shape[1], dtype=reward.dtype, device=reward.device)
    return (reward * discount).sum(1)


def make_evaluation_env(
    family: TaskFamily,
    num_tasks: int = 100,
    seed: int = 12345,
    belief=None,
    device: torch.device | str = "cpu",
) -> TransformedEnv | TaskFamilyEnv:
    """``num_tasks`` fresh tasks drawn from ``seed``, with the online belief when given.

    The same seed gives the same tasks and initial states, so two policies evaluated with
    it are compared on paired tasks.
    """
    generator = torch.Generator(device=device).manual_seed(seed)
    params = family.sample_params((num_tasks,), generator)
    env = TaskFamilyEnv(family, batch_size=[num_tasks], device=device, params=params)
    env.set_seed(seed + 1)
    return env if belief is None else TransformedEnv(env, BeliefTransform(belief))


@torch.no_grad()
def evaluate_in_real_bamdp(
    family: TaskFamily,
    policy: TensorDictModuleBase,
    belief=None,
    num_tasks: int = 100,
    seed: int = 12345,
    gamma: float = 0.99,
    keep_rollout: bool = False,
    device: torch.device | str = "cpu",
) -> EvalResult:
    """Runs ``policy`` deterministically for one horizon in ``num_tasks`` fresh real tasks.

    The belief (when given) is updated online from the real transitions, so a policy
    planned in the simulation BAMDP sees the same augmented state it was trained on.

    Example:
        >>> from torchrl.envs.utils import RandomPolicy
        >>> from iwvi.tasks import ViscousPendulum
        >>> env = make_evaluation_env(ViscousPendulum(), num_tasks=4)
        >>> res = evaluate_in_real_bamdp(ViscousPendulum(), RandomPolicy(env.action_spec), num_tasks=4)
        >>> res.per_task.shape
        torch.Size([4])
    """
    env = make_evaluation_env(family, num_tasks, seed, belief, device)
    with torch.random.fork_rng(devices=[]), set_exploration_type(ExplorationType.DETERMINISTIC):
        torch.manual_seed(seed + 2)  # for policies that sample anyway (random baselines)
        rollout = env.rollout(family.horizon, policy, break_when_any_done=False)
    returns = discounted_returns(rollout["next", "reward"], gamma)
    params = rollout["task_params"][:, 0]
    return EvalResult(returns, params, rollout if keep_rollout else None)
