"""Task families (real BAMDPs) as batched torch dynamics, TorchRL and gymnasium envs.

Importing ``iwvi`` (or this package) registers the gymnasium ids.

Example:
    >>> import gymnasium as gym
    >>> import iwvi
    >>> env = gym.make("iwvi/ViscousPendulum-v0")
    >>> env.observation_space.shape
    (2,)
"""

from iwvi.tasks.base import TaskFamily
from iwvi.tasks.cartpole import CartpoleSwingUp
from iwvi.tasks.env import TaskFamilyEnv
from iwvi.tasks.gym import GYM_IDS, TaskFamilyGymEnv, register_gym_envs
from iwvi.tasks.laws import (
    DiscreteChoice,
    IndependentLaws,
    LogUniform,
    ParamLaw,
    RandomSign,
    UniformBox,
)
from iwvi.tasks.pendulum import ViscousPendulum, upright_reward
from iwvi.tasks.registry import (
    UnknownFamilyError,
    available_families,
    family_class,
    make_family,
    register_family,
    variant_settings,
)

register_gym_envs()

__all__ = [
    "GYM_IDS",
    "CartpoleSwingUp",
    "DiscreteChoice",
    "IndependentLaws",
    "LogUniform",
    "ParamLaw",
    "RandomSign",
    "TaskFamily",
    "TaskFamilyEnv",
    "TaskFamilyGymEnv",
    "UniformBox",
    "UnknownFamilyError",
    "ViscousPendulum",
    "available_families",
    "family_class",
    "make_family",
    "register_family",
    "register_gym_envs",
    "upright_reward",
    "variant_settings",
]
