"""Single-task gymnasium environments over the batched task families, registered by id.

``gymnasium.make("iwvi/ViscousPendulum-v0")``, ``gymnasium.make("iwvi/CartpoleSwingUp-v0")`` and
``gymnasium.make("iwvi/HalfCheetahMassDamping-v0")`` (with the ``mujoco`` extra) give ordinary
gymnasium envs (float32 observations, a ``Box`` action space, truncation at the
horizon). Each reset draws new task parameters, reported in ``info["task_params"]``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch

from iwvi.tasks.base import TaskFamily
from iwvi.tasks.registry import make_family

__all__ = ["GYM_IDS", "TaskFamilyGymEnv", "register_gym_envs"]

GYM_IDS = {
    "iwvi/ViscousPendulum-v0": "pendulum",
    "iwvi/CartpoleSwingUp-v0": "cartpole",
    "iwvi/HalfCheetahMassDamping-v0": "halfcheetah",  # needs the mujoco extra
}


class TaskFamilyGymEnv(gym.Env):
    """One task of a family as a gymnasium env.

    Args:
        family: a :class:`TaskFamily` or the name of a registered one.
        params: fixed task parameters; when ``None`` every reset draws new ones.
        **family_kwargs: passed to :func:`make_family` when ``family`` is a name.

    Example:
        >>> env = TaskFamilyGymEnv("pendulum")
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, info["task_params"].shape
        ((2,), (1,))
    """

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(
        self, family: TaskFamily | str = "pendulum", params: Any = None, **family_kwargs: Any
    ) -> None:
        self.family = make_family(family, **family_kwargs) if isinstance(family, str) else family
        fam = self.family
        self.action_space = gym.spaces.Box(
            fam.action_low.numpy(), fam.action_high.numpy(), dtype=np.float32
        )
        self.observation_space = gym.spaces.Box(
            -np.inf, np.inf, shape=(fam.state_dim,), dtype=np.float32
        )
        self.fixed_params = None if params is None else torch.as_tensor(params, dtype=torch.float32)
        self._generator = torch.Generator()
        self._state = torch.zeros(fam.state_dim)
        self._params = torch.zeros(fam.param_dim)
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._generator.manual_seed(int(self.np_random.integers(2**62)))
        fam = self.family
        if self.fixed_params is not None:
            self._params = self.fixed_params.clone()
        else:
            self._params = fam.sample_params((), self._generator)
        self._state = fam.sample_initial_state((), self._generator)
        self._steps = 0
        return self._state.numpy().astype(np.float32), {"task_params": self._params.numpy().copy()}

    def step(self, action):
        act = torch.as_tensor(np.asarray(action, dtype=np.float32)).reshape(self.family.action_dim)
        state, self._state = self._state, self.family.step(self._state, act, self._params)
        clipped = self.family.clip_action(act)
        reward = float(self.family.transition_reward(state, clipped, self._state))
        self._steps += 1
        truncated = self._steps >= self.family.horizon
        obs = self._state.numpy().astype(np.float32)
        return obs, reward, False, truncated, {"task_params": self._params.numpy().copy()}


def register_gym_envs() -> None:
    """Registers the ``iwvi/*`` ids with gymnasium (idempotent; done on ``import iwvi.tasks``)."""
    for env_id, family_name in GYM_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="iwvi.tasks.gym:TaskFamilyGymEnv",
                kwargs={"family": family_name},
                max_episode_steps=None,
            )
