"""A task family as a batched TorchRL environment (the real BAMDP)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from iwvi.tasks.base import TaskFamily
from iwvi.tasks.laws import ParamLaw

__all__ = ["TaskFamilyEnv"]


class TaskFamilyEnv(EnvBase):
    """Batched real-BAMDP environment: each of the ``B`` sub-envs is one task of the family.

    Every reset (full or partial) draws fresh task parameters and a fresh initial state for
    the envs being reset. The per-env state (task parameters, step count) lives in the
    tensordict, so partial resets, replay and checkpoints need no special cases. Episodes are
    truncated at the family's horizon and never terminate.

    Keys: ``observation`` (the state ``s``), ``task_params`` (the true parameters: for oracles
    and analysis only), ``step_count``, ``action``, ``("next", "reward")``, and the
    ``done`` / ``terminated`` / ``truncated`` flags.

    Args:
        family: the task family.
        batch_size: leading batch shape, ``()`` for a single env.
        device: where tensors live.
        params: optional fixed task parameters ``[*batch_size, param_dim]`` used instead of
            drawing new ones at each reset (for paired evaluations on given tasks).
        initial_law: optional law of initial states (``dim == state_dim``, e.g. a
            :class:`~iwvi.tasks.laws.UniformBox`) used instead of the family's own, for
            offline data that start elsewhere than the tasks they are evaluated on.

    Example:
        >>> from iwvi.tasks import ViscousPendulum
        >>> env = TaskFamilyEnv(ViscousPendulum(), batch_size=[8])
        >>> _ = env.set_seed(0)
        >>> env.rollout(5).shape
        torch.Size([8, 5])
    """

    def __init__(
        self,
        family: TaskFamily,
        batch_size: Sequence[int] = (),
        device: torch.device | str | None = "cpu",
        params: torch.Tensor | None = None,
        initial_law: ParamLaw | None = None,
    ) -> None:
        super().__init__(device=device, batch_size=torch.Size(batch_size))
        self.family = family
        if initial_law is not None and initial_law.dim != family.state_dim:
            raise ValueError(
                f"initial_law has {initial_law.dim} dimension(s); expected the family's "
                f"state_dim={family.state_dim} ({', '.join(family.state_names)})"
            )
        self.initial_law = initial_law
        if params is not None:
            expected = (*self.batch_size, family.param_dim)
            if tuple(params.shape) != expected:
                raise ValueError(
                    f"params has shape {tuple(params.shape)}; expected {expected} "
                    "(batch_size + (param_dim,))"
                )
            params = params.to(self.device, torch.float32)
        self.fixed_params = params
        self.rng = torch.Generator(device=self.device)
        self._make_specs()

    def _make_specs(self) -> None:
        bs, fam = self.batch_size, self.family
        self.observation_spec = Composite(
            observation=Unbounded(shape=(*bs, fam.state_dim), device=self.device),
            task_params=Unbounded(shape=(*bs, fam.param_dim), device=self.device),
            step_count=Unbounded(shape=(*bs, 1), dtype=torch.int64, device=self.device),
            shape=bs,
            device=self.device,
        )
        self.action_spec = Bounded(
            low=fam.action_low.expand(*bs, fam.action_dim),
            high=fam.action_high.expand(*bs, fam.action_dim),
            shape=(*bs, fam.action_dim),
            device=self.device,
        )
        self.reward_spec = Unbounded(shape=(*bs, 1), device=self.device)
        flag = Categorical(2, shape=(*bs, 1), dtype=torch.bool, device=self.device)
        self.full_done_spec = Composite(
            done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=bs, device=self.device
        )

    def _set_seed(self, seed: int | None) -> None:
        self.rng.manual_seed(int(seed) if seed is not None else torch.seed())

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        bs, fam = self.batch_size, self.family
        if self.fixed_params is not None:
            params = self.fixed_params.clone()
        else:
            params = fam.sample_params(bs, self.rng)
        if self.initial_law is not None:
            state = self.initial_law.sample(bs, self.rng)
        else:
            state = fam.sample_initial_state(bs, self.rng)
        zeros = torch.zeros((*bs, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            observation=state,
            task_params=params,
            step_count=torch.zeros((*bs, 1), dtype=torch.int64, device=self.device),
            done=zeros,
            terminated=zeros.clone(),
            truncated=zeros.clone(),
            batch_size=bs,
            device=self.device,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        fam = self.family
        state = tensordict["observation"]
        action = tensordict["action"]
        params = tensordict["task_params"]
        next_state = fam.step(state, action, params)
        reward = fam.transition_reward(state, fam.clip_action(action), next_state).unsqueeze(-1)
        step_count = tensordict["step_count"] + 1
        truncated = step_count >= fam.horizon
        return TensorDict(
            observation=next_state,
            task_params=params,
            step_count=step_count,
            reward=reward,
            done=truncated.clone(),
            terminated=torch.zeros_like(truncated),
            truncated=truncated,
            batch_size=self.batch_size,
            device=self.device,
        )
