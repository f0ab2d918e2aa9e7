"""The unified objective J(π; model): a policy's penalised discounted return in an env
(docs/concepts.md, "The MM loop").

:class:`ObjectiveEstimator` runs one episode in each of the ``N`` sub-envs of a batched env
(in the simulation BAMDP: the belief prior, a task per sub-env, ``z ~ q_m``, the penalised
reward) and returns the mean discounted return with its standard error and the per-episode
returns. Every estimate re-seeds the env's generator (tasks, latents, start states, model
noise) and the policy's noise stream with the same seed, so two policies, or one policy in
two models of the same latent size, are compared on common random numbers; use
:func:`paired_difference` for their difference. The rollout stays on the device (one host
sync, at the end). The global RNG is left as it was, so a check inside training changes
nothing else in the run.

By default the policy acts with its **mean action** (``ExplorationType.DETERMINISTIC``):
that is the policy the planner returns and the evaluation runs (the paper's Sect. V-B).
``deterministic=False`` scores the stochastic policy instead, its action noise drawn from
a stream seeded with ``seed`` (common across policies of the same action size).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = ["ObjectiveEstimate", "ObjectiveEstimator", "paired_difference", "stratified_tasks"]


class ObjectiveEstimate(NamedTuple):
    """An estimate of J: ``mean ± stderr`` over ``per_episode`` (``[N]``, on the device)."""

    mean: float
    """Mean discounted return over the episodes."""
    stderr: float
    """Standard error of the mean (sample standard deviation / √N)."""
    per_episode: torch.Tensor
    """Discounted return of every episode, ``[N]``, in the env's sub-env order."""


def _summary(values: torch.Tensor) -> ObjectiveEstimate:
    n = values.numel()
    mean, std = values.mean(), values.std() if n > 1 else values.new_tensor(math.nan)
    return ObjectiveEstimate(float(mean), float(std) / math.sqrt(n), values)


def paired_difference(a: ObjectiveEstimate, b: ObjectiveEstimate) -> ObjectiveEstimate:
    """``a − b`` on common random numbers: mean and standard error of the per-episode
    differences (far smaller than the two standard errors when the draws are shared).

    Example:
        >>> a = ObjectiveEstimate(2.0, 0.8, torch.tensor([1.0, 2.0, 3.0]))
        >>> b = ObjectiveEstimate(1.5, 0.8, torch.tensor([0.5, 1.5, 2.5]))
        >>> paired_difference(a, b)[:2]
        (0.5, 0.0)
    """
    if a.per_episode.shape != b.per_episode.shape:
        raise ValueError(
            f"per_episode shapes {tuple(a.per_episode.shape)} and "
            f"{tuple(b.per_episode.shape)} differ; expected estimates on the same episodes"
        )
    return _summary(a.per_episode - b.per_episode)


def stratified_tasks(
    num_episodes: int, num_tasks: int, device: torch.device | str | None = None
) -> torch.Tensor:
    """Task index of each episode, cycling through all tasks (``task_assignment`` of a
    :class:`~iwvi.envs.SimulationBAMDPEnv`): every task's latent law gets
    ``num_episodes / num_tasks`` episodes, which removes the task-draw noise from J.

    Example:
        >>> stratified_tasks(5, 3)
        tensor([0, 1, 2, 0, 1])
    """
    if num_episodes <= 0 or num_tasks <= 0:
        raise ValueError(f"num_episodes={num_episodes}, num_tasks={num_tasks}; expected both > 0")
    return torch.arange(num_episodes, device=device) % num_tasks


class ObjectiveEstimator:
    """Estimates J(π) = E[Σ_t γ^t r_t] over one episode in each sub-env of ``env``.

    Args:
        env: a batched TorchRL env (``batch_size == [N]``, one episode per sub-env), e.g. a
            :class:`~iwvi.envs.SimulationBAMDPEnv` with
            ``task_assignment=stratified_tasks(N, M)``; owned by the estimator (it is
            re-seeded and reset at every estimate).
        gamma: discount factor.
        seed: seed of the common random numbers.
        max_steps: steps per episode; ``None``: ``env.family.horizon``. Rewards after an
            episode's first ``done`` are not counted.
        deterministic: act with the policy's mean action (default) or sample it.

    Example:
        >>> from tensordict.nn import TensorDictModule
        >>> from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
        >>> estimator = ObjectiveEstimator(TaskFamilyEnv(ViscousPendulum(), [8]), gamma=0.99)
        >>> still = TensorDictModule(lambda obs: torch.zeros(*obs.shape[:-1], 1),
        ...     in_keys=["observation"], out_keys=["action"])
        >>> a, b = estimator.estimate(still), estimator.estimate(still)
        >>> a.per_episode.shape, a.mean == b.mean, paired_difference(a, b).mean
        (torch.Size([8]), True, 0.0)
        >>> -200 < a.mean < 0
        True
    """

    def __init__(
        self,
        env: EnvBase,
        gamma: float,
        seed: int = 0,
        max_steps: int | None = None,
        deterministic: bool = True,
    ) -> None:
        if env.batch_dims != 1 or env.batch_size[0] < 2:
            raise ValueError(
                f"env.batch_size={list(env.batch_size)}; expected [N] with N >= 2 episodes"
            )
        if not 0 < gamma <= 1:
            raise ValueError(f"gamma={gamma}; expected in (0, 1]")
        if max_steps is None:
            family = getattr(env, "family", None)
            if family is None:
                raise ValueError("max_steps=None needs an env with a .family (its horizon)")
            max_steps = int(family.horizon)
        if max_steps <= 0:
            raise ValueError(f"max_steps={max_steps}; expected > 0")
        self.env, self.gamma, self.seed = env, float(gamma), int(seed)
        self.max_steps, self.deterministic = max_steps, deterministic

    @property
    def num_episodes(self) -> int:
        """Episodes per estimate (the env's batch size)."""
        return self.env.batch_size[0]

    @torch.no_grad()
    def estimate(self, policy: TensorDictModuleBase) -> ObjectiveEstimate:
        """J of ``policy`` (reads the env's observation, writes ``"action"``) on the common
        random numbers of this estimator's seed."""
        env = self.env
        device = torch.device(env.device) if env.device is not None else torch.device("cpu")
        mode = ExplorationType.DETERMINISTIC if self.deterministic else ExplorationType.RANDOM
        forked = [device] if device.type == "cuda" else []
        with torch.random.fork_rng(devices=forked), set_exploration_type(mode):
            if device.type == "cuda":
                with torch.cuda.device(device):
                    torch.cuda.manual_seed(self.seed)
            else:
                torch.default_generator.manual_seed(self.seed)
            env.set_seed(self.seed)
            td = env.reset()
            total = torch.zeros(env.batch_size, device=device)
            alive = torch.ones(env.batch_size, dtype=torch.bool, device=device)
            discount = 1.0
            for _ in range(self.max_steps):
                nxt = env.step(policy(td)).get("next")
                reward = nxt.get("reward").squeeze(-1)
                total += torch.where(alive, reward * discount, torch.zeros_like(reward))
                alive &= ~nxt.get("done").squeeze(-1)
                discount *= self.gamma
                td = nxt
        return _summary(total)
