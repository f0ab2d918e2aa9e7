"""SAC networks as TorchRL modules: a tanh-Gaussian actor and a Q-value network.

Both read a list of observation keys and concatenate them inside the module, so the same
builder serves the real task families (``["observation"]``) and the simulation BAMDP
(``["observation", ("belief", "loc"), ("belief", "log_var")]``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule, inv_softplus
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Composite, TensorSpec
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, ValueEstimators

__all__ = [
    "ACTOR_STDS",
    "INITS",
    "LOG_STD_MAX",
    "LOG_STD_MIN",
    "SCALE_LB",
    "SCALE_MAPPING",
    "SCALE_MIN",
    "SCALE_SHIFT",
    "ObservationFeatures",
    "SACModules",
    "action_bounds",
    "make_sac_loss",
    "make_sac_modules",
    "make_sac_optimizer",
    "resolve_angle_dims",
]

SCALE_MAPPING = "biased_softplus_1.0"
"""Maps the actor's raw scale output to the Gaussian std: ``softplus(x + b) + 0.01``, 1 at 0."""
SCALE_LB = 1e-4
"""Lower bound of the actor's Gaussian std."""
SCALE_MIN = 0.01
"""The ``+ 0.01`` of :data:`SCALE_MAPPING` (``biased_softplus``'s default ``min_val``)."""
SCALE_SHIFT = inv_softplus(1.0 - SCALE_MIN)
"""The ``b`` of :data:`SCALE_MAPPING`: ``softplus(b) + SCALE_MIN = 1``."""
ACTOR_STDS = ("softplus", "exp_clamp")
"""The actor's std mappings: ``softplus(x + b) + 0.01`` (:data:`SCALE_MAPPING`) or
``exp(clamp(x, LOG_STD_MIN, LOG_STD_MAX))`` (the authors' SAC)."""
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
"""The clamp of the log std of the ``exp_clamp`` mapping."""
INITS = ("default", "xavier")
"""Initialisations of the SAC networks: PyTorch's default, or Xavier-uniform weights and zero
biases (the authors' SAC)."""


def _runs(columns: Sequence[int]) -> list[tuple[int, int]]:
    """Sorted columns as ``[(start, stop), ...]`` runs of consecutive indices."""
    runs: list[tuple[int, int]] = []
    for c in columns:
        if runs and runs[-1][1] == c:
            runs[-1] = (runs[-1][0], c + 1)
        else:
            runs.append((c, c + 1))
    return runs


class ObservationFeatures(nn.Module):
    """What the actor and critics see of the concatenated observation: the angle columns
    ``θ`` are replaced by ``(sin θ, cos θ)``, in the layout of the model's
    :class:`~iwvi.models.nets.AngleFeatures` (other columns, sines, cosines), followed by
    the bounded unwrapped angle ``clamp(θ / (2π·turns), -1, 1)``.

    The reward needs the unwrapped angle (upright is ``θ = 0``, not ``2π``), so the turn
    information stays readable, but bounded: beyond ``turns`` full turns every angle looks
    the same, so a critic cannot extrapolate to the huge angles a spinning policy reaches.
    The columns are taken by slicing (no index buffers: TorchRL's functional losses would
    treat buffers as parameters and hand them to Adam and ``SoftUpdate``).

    Args:
        in_dim: size of the concatenated observation.
        angle_dims: its angle columns.
        turns: full turns (each way) the bounded angle resolves.

    Example:
        >>> feat = ObservationFeatures(3, angle_dims=(0,), turns=2.0)
        >>> feat(torch.tensor([[-math.pi, 1.0, 0.5], [100.0, 1.0, 0.5]])).round(decimals=3) + 0
        tensor([[ 1.0000,  0.5000,  0.0000, -1.0000, -0.2500],
                [ 1.0000,  0.5000, -0.5060,  0.8620,  1.0000]])
        >>> feat.out_dim
        5
    """

    def __init__(self, in_dim: int, angle_dims: Sequence[int], turns: float = 2.0) -> None:
        super().__init__()
        angles = sorted(set(angle_dims))
        if not angles or not all(0 <= d < in_dim for d in angles):
            raise ValueError(f"angle_dims={tuple(angle_dims)}; expected indices in [0, {in_dim})")
        if turns <= 0:
            raise ValueError(f"turns={turns}; expected > 0")
        self.angle_runs = _runs(angles)
        self.keep_runs = _runs([d for d in range(in_dim) if d not in angles])
        self.scale = 1.0 / (2 * math.pi * turns)
        self.out_dim = in_dim + 2 * len(angles)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        theta = torch.cat([x[..., a:b] for a, b in self.angle_runs], -1)
        kept = [x[..., a:b] for a, b in self.keep_runs]
        bounded = (theta * self.scale).clamp(-1.0, 1.0)
        return torch.cat((*kept, theta.sin(), theta.cos(), bounded), -1)


class _ExpClampScale(nn.Module):
    """``(loc, exp(clamp(raw, LOG_STD_MIN, LOG_STD_MAX)))`` of an output split in two."""

    def forward(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc, raw = out.chunk(2, -1)
        return loc, raw.clamp(LOG_STD_MIN, LOG_STD_MAX).exp()


class _GaussianHead(nn.Module):
    """An MLP on the concatenated inputs whose output is split into ``(loc, scale)``."""

    def __init__(
        self,
        in_features: int,
        action_dim: int,
        hidden: Sequence[int],
        features: ObservationFeatures | None = None,
        actor_std: str = "softplus",
    ) -> None:
        super().__init__()
        self.features = features
        self.mlp = MLP(
            in_features=in_features if features is None else features.out_dim,
            out_features=2 * action_dim,
            num_cells=list(hidden),
            activation_class=nn.ReLU,
        )
        if actor_std == "softplus":
            self.extractor = NormalParamExtractor(scale_mapping=SCALE_MAPPING, scale_lb=SCALE_LB)
        else:
            self.extractor = _ExpClampScale()

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.features is None:
            return self.extractor(self.mlp(*inputs))
        return self.extractor(self.mlp(self.features(torch.cat(inputs, -1))))


class _FeatureQValue(nn.Module):
    """A Q-value MLP on ``(features(observation), action)``."""

    def __init__(self, features: ObservationFeatures, action_dim: int, hidden: Sequence[int]):
        super().__init__()
        self.features = features
        self.mlp = MLP(
            in_features=features.out_dim + action_dim,
            out_features=1,
            num_cells=list(hidden),
            activation_class=nn.ReLU,
        )

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        *obs, action = inputs
        return self.mlp(self.features(torch.cat(obs, -1)), action)


class SACModules(NamedTuple):
    """The actor and the (single) Q-value network; ``SACLoss`` makes the twin copies."""

    actor: ProbabilisticActor
    qvalue: ValueOperator
    features: ObservationFeatures | None = None
    """The observation features both networks apply first (``None``: the raw observation)."""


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
    angle_dims: Sequence[int] = (),
    angle_turns: float = 2.0,
    actor_std: str = "softplus",
    init: str = "default",
) -> SACModules:
    """Builds the SAC actor (tanh-Gaussian over the action bounds) and one Q-value network.

    Args:
        env_or_specs: a TorchRL env, or its ``(observation_spec, action_spec)``.
        obs_keys: observation entries the networks read, concatenated in this order.
        hidden: hidden layer widths of both MLPs (ReLU).
        action_key: where the action is read and written.
        angle_dims: columns of the concatenated observation both networks read through
            :class:`ObservationFeatures` (``()``: the raw observation, the default).
        angle_turns: the turns the bounded angle feature resolves.
        actor_std: the actor's std mapping, one of :data:`ACTOR_STDS`.
        init: the networks' initialisation, one of :data:`INITS`.

    Returns:
        :class:`SACModules` with ``actor`` (a ``ProbabilisticActor`` writing ``action_key``),
        ``qvalue`` (a ``ValueOperator`` writing ``"state_action_value"``) and ``features``
        (shared by both, ``None`` without angle dims).

    Example:
        >>> from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
        >>> env = TaskFamilyEnv(ViscousPendulum(), batch_size=[3])
        >>> nets = make_sac_modules(env, hidden=(8,))
        >>> td = nets.qvalue(nets.actor(env.reset()))
        >>> td["action"].shape, td["state_action_value"].shape
        (torch.Size([3, 1]), torch.Size([3, 1]))
    """
    observation_spec, action_spec = _specs(env_or_specs)
    if actor_std not in ACTOR_STDS:
        raise ValueError(f"actor_std={actor_std!r}; expected one of {ACTOR_STDS}")
    if init not in INITS:
        raise ValueError(f"init={init!r}; expected one of {INITS}")
    obs_keys = list(obs_keys)
    if not obs_keys:
        raise ValueError("obs_keys is empty; expected at least one observation key")
    obs_dim = sum(observation_spec[key].shape[-1] for key in obs_keys)
    action_dim = action_spec.shape[-1]
    low, high = action_bounds(action_spec)

    features = ObservationFeatures(obs_dim, angle_dims, angle_turns) if angle_dims else None
    head = TensorDictModule(
        _GaussianHead(obs_dim, action_dim, hidden, features, actor_std),
        in_keys=obs_keys,
        out_keys=["loc", "scale"],
    )
    actor = ProbabilisticActor(
        head,
        in_keys=["loc", "scale"],
        out_keys=[action_key],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": low, "high": high},
        default_interaction_type=ExplorationType.RANDOM,
    )
    if features is None:
        q_net: nn.Module = MLP(
            in_features=obs_dim + action_dim,
            out_features=1,
            num_cells=list(hidden),
            activation_class=nn.ReLU,
        )
    else:
        q_net = _FeatureQValue(features, action_dim, hidden)
    qvalue = ValueOperator(q_net, in_keys=[*obs_keys, action_key])
    if init == "xavier":
        for module in (*head.modules(), *q_net.modules()):
            if isinstance(module, nn.Linear):
                nn.init.xavier_uniform_(module.weight)
                nn.init.zeros_(module.bias)
    return SACModules(actor, qvalue, features)


def resolve_angle_dims(
    env: EnvBase, enabled: bool, angle_dims: Sequence[int] | None = None
) -> tuple[int, ...]:
    """The angle columns the SAC networks read as :class:`ObservationFeatures`.

    ``()`` when ``enabled`` is false; else ``angle_dims``, or (``None``) the env's
    ``family.angle_dims``, which index the first observation key (the state); a family with
    no angles gives ``()`` (the networks read the raw observation).

    Example:
        >>> from iwvi.tasks import TaskFamilyEnv, CartpoleSwingUp
        >>> env = TaskFamilyEnv(CartpoleSwingUp(), [2])
        >>> resolve_angle_dims(env, True), resolve_angle_dims(env, False)
        ((2,), ())
    """
    if not enabled:
        if angle_dims:
            raise ValueError(f"angle_dims={tuple(angle_dims)} needs angle_features=True")
        return ()
    if angle_dims is None:
        family = getattr(env, "family", None)
        if family is None:
            raise ValueError("angle_features=True needs angle_dims or an env with a .family")
        angle_dims = family.angle_dims
    return tuple(angle_dims)


def make_sac_loss(
    nets: SACModules,
    action_spec: TensorSpec,
    alpha: float,
    gamma: float,
    device: torch.device | str = "cpu",
) -> SACLoss:
    """TorchRL's ``SACLoss`` over ``nets``: two Q-networks, squared error, a fixed
    temperature ``alpha`` and TD(0) targets of discount ``gamma``.

    Example:
        >>> from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
        >>> env = TaskFamilyEnv(ViscousPendulum(), batch_size=[2])
        >>> nets = make_sac_modules(env, ["observation"], (8, 8))
        >>> loss = make_sac_loss(nets, env.action_spec_unbatched, alpha=0.2, gamma=0.99)
        >>> loss.num_qvalue_nets
        2
    """
    loss = SACLoss(
        nets.actor.to(device),
        nets.qvalue.to(device),
        num_qvalue_nets=2,
        loss_function="l2",
        alpha_init=alpha,
        fixed_alpha=True,
        action_spec=action_spec,
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return loss


def make_sac_optimizer(
    loss: SACLoss,
    actor_lr: float,
    critic_lr: float,
    fused: bool = False,
    capturable: bool = False,
) -> torch.optim.Adam:
    """One Adam over the actor's parameters (group 0, ``actor_lr``) and the Q-networks'
    (group 1, ``critic_lr``); ``capturable`` keeps its step counts on the device, so that a
    CUDA graph can capture its step.

    Example:
        >>> from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
        >>> env = TaskFamilyEnv(ViscousPendulum(), batch_size=[2])
        >>> loss = make_sac_loss(make_sac_modules(env, ["observation"], (8, 8)),
        ...     env.action_spec_unbatched, alpha=0.2, gamma=0.99)
        >>> [group["lr"] for group in make_sac_optimizer(loss, 3e-4, 1e-3).param_groups]
        [0.0003, 0.001]
    """
    groups = [
        {"params": list(loss.actor_network_params.values(True, True)), "lr": actor_lr},
        {"params": list(loss.qvalue_network_params.values(True, True)), "lr": critic_lr},
    ]
    return torch.optim.Adam(groups, fused=fused, capturable=capturable)
