"""The peers' networks as TorchRL modules: a deterministic actor (TD3+BC, BC), a
tanh-Gaussian actor (IQL, CQL), a Q-value network and a state-value network.

Every network reads a list of observation keys, concatenated in order, through
:class:`StandardizedInputs`: the angle columns of the state as ``(sin, cos, bounded angle)``
(:class:`~iwvi.planning.modules.ObservationFeatures`, as the planned policy sees them), then
standardised by the offline data's mean and standard deviation (TD3+BC's normalisation).
The statistics are constant buffers: no gradient reaches them, and a soft target update of
a constant leaves it unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType
from torchrl.modules import MLP, Actor, ProbabilisticActor, TanhNormal, ValueOperator

from iwvi.planning.modules import ObservationFeatures, action_bounds

__all__ = ["PeerNets", "StandardizedInputs", "make_peer_nets"]

SCALE_LB = 0.1
"""Lower bound of the stochastic actor's std (the sota configs' ``scale_lb``)."""


class StandardizedInputs(nn.Module):
    """``(features(cat(inputs)) − mean) / std`` with the statistics of ``samples``.

    Args:
        samples: ``[n, in_dim]`` concatenated observations of the offline data.
        angle_dims: columns that are angles (read as sin, cos and a bounded angle).

    Example:
        >>> samples = torch.randn(500, 3) * 4 + 2
        >>> inputs = StandardizedInputs(samples)
        >>> out = inputs(samples[:, :2], samples[:, 2:])
        >>> bool(out.mean(0).abs().max() < 1e-4), inputs.out_dim
        (True, 3)
    """

    def __init__(self, samples: torch.Tensor, angle_dims: Sequence[int] = ()) -> None:
        super().__init__()
        in_dim = samples.shape[-1]
        self.features = ObservationFeatures(in_dim, angle_dims) if angle_dims else None
        encoded = samples if self.features is None else self.features(samples)
        self.out_dim = encoded.shape[-1]
        self.register_buffer("loc", encoded.mean(0))
        self.register_buffer("scale", encoded.std(0).clamp_min(1e-3))

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        x = torch.cat(inputs, -1)
        if self.features is not None:
            x = self.features(x)
        return (x - self.loc) / self.scale


class _ObservationMLP(nn.Module):
    """An MLP on the standardised observation (and, for a critic, the action)."""

    def __init__(
        self, inputs: StandardizedInputs, extra_in: int, out: int, hidden: Sequence[int]
    ) -> None:
        super().__init__()
        self.inputs, self.extra_in = inputs, extra_in
        self.mlp = MLP(
            in_features=inputs.out_dim + extra_in,
            out_features=out,
            num_cells=list(hidden),
            activation_class=nn.ReLU,
        )

    def forward(self, *tensors: torch.Tensor) -> torch.Tensor:
        if self.extra_in:
            *obs, extra = tensors
            return self.mlp(self.inputs(*obs), extra)
        return self.mlp(self.inputs(*tensors))


class _BoundedTanh(nn.Module):
    """``centre + half_range · tanh(x)``: the deterministic actor's output in the action box."""

    def __init__(self, net: nn.Module, low: torch.Tensor, high: torch.Tensor) -> None:
        super().__init__()
        self.net = net
        self.register_buffer("centre", (high + low) / 2)
        self.register_buffer("half_range", (high - low) / 2)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.centre + self.half_range * torch.tanh(self.net(*inputs))


class _GaussianHead(nn.Module):
    """``(loc, scale)`` of the tanh-Gaussian actor from an MLP's split output."""

    def __init__(self, mlp: _ObservationMLP) -> None:
        super().__init__()
        self.mlp = mlp
        self.extractor = NormalParamExtractor(scale_lb=SCALE_LB)

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.extractor(self.mlp(*inputs))


class PeerNets(NamedTuple):
    """A peer's networks (the loss makes the twin Q copies and the targets)."""

    actor: TensorDictModule
    """writes ``action``: deterministic (:class:`~torchrl.modules.Actor`) or a
    ``ProbabilisticActor`` (its deterministic mode is the tanh of the Gaussian's mean)"""
    qvalue: ValueOperator | None
    """writes ``state_action_value`` (``None`` for BC)"""
    value: ValueOperator | None
    """writes ``state_value`` (IQL only)"""


def make_peer_nets(
    algo: str,
    obs_keys: Sequence[NestedKey],
    samples: torch.Tensor,
    action_spec: Bounded,
    hidden: Sequence[int] = (256, 256),
    angle_dims: Sequence[int] = (),
) -> PeerNets:
    """The networks of ``algo`` reading ``obs_keys`` (``samples``: their concatenation over
    the offline data, for the input statistics).

    Example:
        >>> spec = Bounded(-2.0, 2.0, shape=(1,))
        >>> nets = make_peer_nets("iql", ["observation"], torch.randn(64, 3), spec, (16,))
        >>> from tensordict import TensorDict
        >>> td = nets.qvalue(nets.actor(TensorDict(observation=torch.randn(5, 3), batch_size=[5])))
        >>> td["action"].shape, td["state_action_value"].shape, nets.value is not None
        (torch.Size([5, 1]), torch.Size([5, 1]), True)
    """
    obs_keys = list(obs_keys)
    low, high = action_bounds(action_spec)
    action_dim = low.shape[-1]

    def inputs() -> StandardizedInputs:  # one per network: buffers only, no shared identity
        return StandardizedInputs(samples, angle_dims)

    if algo in ("td3bc", "bc"):
        net = _BoundedTanh(_ObservationMLP(inputs(), 0, action_dim, hidden), low, high)
        actor: TensorDictModule = Actor(net, in_keys=obs_keys, spec=action_spec)
    else:
        head = _GaussianHead(_ObservationMLP(inputs(), 0, 2 * action_dim, hidden))
        actor = ProbabilisticActor(
            TensorDictModule(head, in_keys=obs_keys, out_keys=["loc", "scale"]),
            in_keys=["loc", "scale"],
            spec=action_spec,
            distribution_class=TanhNormal,
            distribution_kwargs={"low": low, "high": high},
            default_interaction_type=ExplorationType.RANDOM,
        )
    qvalue = value = None
    if algo != "bc":
        q_net = _ObservationMLP(inputs(), action_dim, 1, hidden)
        qvalue = ValueOperator(q_net, in_keys=[*obs_keys, "action"])
    if algo == "iql":
        v_net = _ObservationMLP(inputs(), 0, 1, hidden)
        value = ValueOperator(v_net, in_keys=obs_keys, out_keys=["state_value"])
    return PeerNets(actor, qvalue, value)
