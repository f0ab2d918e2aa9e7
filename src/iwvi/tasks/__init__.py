"""Task families (real BAMDPs) as batched torch dynamics, TorchRL and gymnasium envs.

Example:
    >>> import gymnasium as gym
    >>> import iwvi.tasks
    >>> env = gym.make("iwvi/ViscousPendulum-v0")
    >>> env.observation_space.shape
    (2,)
"""

from iwvi.tasks.base import TaskFamily, UniformBox
from iwvi.tasks.cartpole import CartpoleSwingUp
from iwvi.tasks.env import TaskFamilyEnv
from iwvi.tasks.gym import GYM_IDS, TaskFamilyGymEnv, register_gym_envs
from iwvi.tasks.pendulum import ViscousPendulum, upright_reward
from iwvi.tasks.registry import available_families, make_family, register_family

register_gym_envs()

__all__ = [
    "GYM_IDS",
    "CartpoleSwingUp",
    "TaskFamily",
    "TaskFamilyEnv",
    "TaskFamilyGymEnv",
    "UniformBox",
    "ViscousPendulum",
    "available_families",
    "make_family",
    "register_family",
    "register_gym_envs",
    "upright_reward",
]
