"""SAC networks as TorchRL modules: a tanh-Gaussian actor and a Q-value network.

Both read a list of observation keys and concatenate them inside the module, so the same
builder serves the real task families (``["observation"]``) and the simulation BAMDP
(``["observation", ("belief", "loc"), ("belief", "log_var")]``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Composite, TensorSpec
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

__all__ = ["SCALE_LB", "SCALE_MAPPING", "SACModules", "action_bounds", "make_sac_modules"]

SCALE_MAPPING = "biased_softplus_1.0"
"""Maps the actor's raw scale output to the Gaussian std: ``softplus(x + b) + 0.01``, 1 at 0."""
SCALE_LB = 1e-4
"""Lower bound of the actor's Gaussian std."""


class _GaussianHead(nn.Module):
    """An MLP on the concatenated inputs whose output is split into ``(loc, scale)``."""

    def __init__(self, in_features: int, action_dim: int, hidden: Sequence[int]) -> None:
        super().__init__()
        self.mlp = MLP(
            in_features=in_features,
            out_features=2 * action_dim,
            num_cells=list(hidden),
            activation_class=nn.ReLU,
        )
        self.extractor = NormalParamExtractor(scale_mapping=SCALE_MAPPING, scale_lb=SCALE_LB)

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.extractor(self.mlp(*inputs))


class SACModules(NamedTuple):
    """The actor and the (single) Q-value network; ``SACLoss`` makes the twin copies."""

    actor: ProbabilisticActor
    qvalue: ValueOperator


def action_bounds(action_spec: TensorSpec) -> tuple[torch.Tensor, torch.Tensor]:
    """``(low, high)`` of a bounded action spec, shape ``[action_dim]`` (batch dims dropped).

    Example:
        >>> from torchrl.data import Bounded
        >>> action_bounds(Bounded(-2.0, 2.0, shape=(4, 1)))
        (tensor([-2.]), tensor([2.]))
    """
    space = getattr(action_spec, "space", None)
    if space is None or not hasattr(space, "low"):
        raise TypeError(f"action spec must be bounded (torchrl.data.Bounded); got {action_spec}")
    dim = action_spec.shape[-1]
    low, high = space.low.reshape(-1, dim), space.high.reshape(-1, dim)
    if not (bool((low == low[0]).all()) and bool((high == high[0]).all())):
        raise ValueError("action bounds must be the same for every batch element")
    return low[0].float(), high[0].float()


def _specs(env_or_specs: EnvBase | tuple[Composite, TensorSpec]) -> tuple[Composite, TensorSpec]:
    if isinstance(env_or_specs, EnvBase):
        return env_or_specs.observation_spec, env_or_specs.action_spec
    observation_spec, action_spec = env_or_specs
    return observation_spec, action_spec


def make_sac_modules(
    env_or_specs: EnvBase | tuple[Composite, TensorSpec],
    obs_keys: Sequence[NestedKey] = ("observation",),
    hidden: Sequence[int] = (256, 256),
    action_key: NestedKey = "action",
) -> SACModules:
    """Builds the SAC actor (tanh-Gaussian over the action bounds) and one Q-value network.

    Args:
        env_or_specs: a TorchRL env, or its ``(observation_spec, action_spec)``.
        obs_keys: observation entries the networks read, concatenated in this order.
        hidden: hidden layer widths of both MLPs (ReLU).
        action_key: where the action is read and written.

    Returns:
        :class:`SACModules` with ``actor`` (a ``ProbabilisticActor`` writing ``action_key``)
        and ``qvalue`` (a ``ValueOperator`` writing ``"state_action_value"``).

    Example:
        >>> from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
        >>> env = TaskFamilyEnv(ViscousPendulum(), batch_size=[3])
        >>> nets = make_sac_modules(env, hidden=(8,))
        >>> td = nets.qvalue(nets.actor(env.reset()))
        >>> td["action"].shape, td["state_action_value"].shape
        (torch.Size([3, 1]), torch.Size([3, 1]))
    """
    observation_spec, action_spec = _specs(env_or_specs)
    obs_keys = list(obs_keys)
    if not obs_keys:
        raise ValueError("obs_keys is empty; expected at least one observation key")
    obs_dim = sum(observation_spec[key].shape[-1] for key in obs_keys)
    action_dim = action_spec.shape[-1]
    low, high = action_bounds(action_spec)

    head = TensorDictModule(
        _GaussianHead(obs_dim, action_dim, hidden), in_keys=obs_keys, out_keys=["loc", "scale"]
    )
    actor = ProbabilisticActor(
        head,
        in_keys=["loc", "scale"],
        out_keys=[action_key],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": low, "high": high},
        default_interaction_type=ExplorationType.RANDOM,
    )
    qvalue = ValueOperator(
        MLP(
            in_features=obs_dim + action_dim,
            out_features=1,
            num_cells=list(hidden),
            activation_class=nn.ReLU,
        ),
        in_keys=[*obs_keys, action_key],
    )
    return SACModules(actor, qvalue)
