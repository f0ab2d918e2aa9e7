"""A hand-written SAC gradient pass with the losses and gradients of TorchRL's ``SACLoss``.

:class:`FusedSACGradients` computes, in one forward and one manual backward pass, the
gradients that ``(loss_actor + loss_qvalue).backward()`` gives for a
``SACLoss(value_network=None, fixed_alpha=True, loss_function="l2")`` built on the actor
and Q-network of :func:`~iwvi.planning.modules.make_sac_modules`, given their parameter
tensors (shared with the optimisers, ``SoftUpdate``, checkpoints) and the hyperparameters.
What makes it faster than the autograd path:

- the actor runs once on ``[s'; s]`` (target action and reparameterised action together);
- the twin Q-networks run as batched matmuls on their stacked ``[2, out, in]`` weights;
  on ``(s, ã)`` only the input gradient is propagated (the actor loss sees detached
  Q-parameters), on ``(s, a)`` only the weight gradients;
- no autograd graph, no TensorDict or distribution objects on the hot path;
- optionally (``bf16=True``), the hidden-layer matmuls and activations use bfloat16 while
  the master weights, the first layer (belief means that differ in the third digit would not
  survive bfloat16 rounding), the heads, the losses and the gradients stay float32.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.objectives import SACLoss

from iwvi.planning.modules import SCALE_LB, SCALE_MIN, SCALE_SHIFT

__all__ = ["FusedSACGradients", "SACBatch", "native_bf16"]

_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))


def native_bf16(device: str | torch.device = "cpu") -> bool:
    """Whether ``device`` multiplies bfloat16 matrices in hardware: a CUDA GPU that supports
    bf16, or a CPU with AMX tiles or AVX512-BF16. Elsewhere bf16 matmuls are emulated and
    slower than float32 (256×256 on an AVX512 CPU without them: 5× slower).

    Example:
        >>> isinstance(native_bf16("cpu"), bool)
        True
    """
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type != "cpu":
        return False
    probes = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    return any(getattr(torch.cpu, name, lambda: False)() for name in probes)


class SACBatch(NamedTuple):
    """A batch of transitions as plain tensors (``n`` rows)."""

    obs: torch.Tensor
    """Concatenated observation keys, ``[n, obs_dim]``."""
    action: torch.Tensor
    """Action taken, ``[n, action_dim]``."""
    reward: torch.Tensor
    """Reward, ``[n]``."""
    terminated: torch.Tensor
    """True where the episode terminated (no bootstrap), ``[n]`` bool."""
    next_obs: torch.Tensor
    """Concatenated next observation keys, ``[n, obs_dim]``."""

    @classmethod
    def from_tensordict(
        cls,
        td: TensorDictBase,
        obs_keys: list[NestedKey],
        action_key: NestedKey = "action",
    ) -> SACBatch:
        """Reads a TorchRL transition batch (``[..., n]``; leading dims are kept).

        Example:
            >>> from tensordict import TensorDict
            >>> td = TensorDict(observation=torch.zeros(4, 2), action=torch.zeros(4, 1),
            ...     next=TensorDict(observation=torch.ones(4, 2), reward=torch.ones(4, 1),
            ...     terminated=torch.zeros(4, 1, dtype=torch.bool), batch_size=[4]),
            ...     batch_size=[4])
            >>> SACBatch.from_tensordict(td, ["observation"]).next_obs.shape
            torch.Size([4, 2])
        """
        nxt = td.get("next")
        return cls(
            obs=torch.cat([td.get(key) for key in obs_keys], -1),
            action=td.get(action_key),
            reward=nxt.get("reward").squeeze(-1),
            terminated=nxt.get("terminated").squeeze(-1),
            next_obs=torch.cat([nxt.get(key) for key in obs_keys], -1),
        )


def _linear_layers(module: nn.Module) -> list[str]:
    return [name for name, sub in module.named_modules() if isinstance(sub, nn.Linear)]


def _layer_params(params: TensorDictBase, names: list[str]) -> list[tuple[torch.Tensor, ...]]:
    """``[(weight, bias), ...]`` for the given ``nn.Linear`` submodule names."""
    return [
        (params.get((*name.split("."), "weight")), params.get((*name.split("."), "bias")))
        for name in names
    ]


def _affine(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``x wᵀ + b`` for one layer (``w`` ``[out, in]``) or stacked layers (``[2, out, in]``)."""
    if w.dim() == 2:
        return torch.addmm(b, x, w.t())
    return torch.baddbmm(b.unsqueeze(-2), x, w.mT)


def _mm(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``a @ b`` as ``mm`` or ``bmm`` (``matmul``'s generic path is slower in bfloat16)."""
    return torch.mm(a, b) if a.dim() == 2 else torch.bmm(a, b)


def _relu_grad(grad: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    return torch.ops.aten.threshold_backward(grad, out, 0)


class _Activations(NamedTuple):
    inputs: torch.Tensor
    """The MLP's input (float32)."""
    hidden: list[torch.Tensor]
    """Hidden activations (compute dtype): ReLU outputs, except the last hidden layer's
    pre-activation (its ReLU output is :attr:`last`); both give the same ReLU mask."""
    last: torch.Tensor
    """The last hidden activation in float32 (input of the float32 head)."""


class _Weights(NamedTuple):
    """The weights of one update, prepared once and shared by the forwards and backwards."""

    first: torch.Tensor
    """First-layer weight with its bias as an extra input column (float32)."""
    hidden_biases: list[torch.Tensor]
    """Biases of the hidden×hidden layers (compute dtype)."""
    compute: list[torch.Tensor]
    """Every layer's weight in the compute dtype."""


class _MLP:
    """Forward and manual backward of a ReLU MLP given as ``[(weight, bias), ...]``.

    Hidden activations and the matmuls that produce or consume them use ``dtype``; the
    first layer (on ``[x, 1]``, so its bias needs no broadcast copy) and the head stay in
    float32. Weights may be stacked ``[2, out, in]`` (twin Q-networks): activations are then
    ``[2, rows, features]``.
    """

    def __init__(self, layers: list[tuple[torch.Tensor, ...]], dtype: torch.dtype) -> None:
        self.layers, self.dtype = layers, dtype

    def prepare(self) -> _Weights:
        (w0, b0), *hidden, _ = self.layers
        return _Weights(
            first=torch.cat([w0, b0.unsqueeze(-1)], -1),
            hidden_biases=[b.to(self.dtype) for _, b in hidden],
            compute=[w.to(self.dtype) for w, _ in self.layers],
        )

    def forward(self, x: torch.Tensor, weights: _Weights) -> tuple[_Activations, torch.Tensor]:
        w_out, b_out = self.layers[-1]
        x1 = torch.cat([x, x.new_ones(*x.shape[:-1], 1)], -1)
        h = _mm(x1, weights.first.mT).relu_()
        acts, last = [h.to(self.dtype)], h
        for i, (w, b) in enumerate(zip(weights.compute[1:-1], weights.hidden_biases, strict=True)):
            pre = _affine(acts[-1], w, b)
            if i < len(weights.hidden_biases) - 1:
                acts.append(pre.relu_())
            else:
                # ReLU and float32 cast in one pass; the pre-activation gives the same mask.
                acts.append(pre)
                last = torch.maximum(pre, pre.new_zeros(1, dtype=torch.float32))
        return _Activations(x, acts, last), _affine(last, w_out, b_out)

    def param_grads(
        self, acts: _Activations, d_out: torch.Tensor, weights: _Weights
    ) -> list[torch.Tensor]:
        """``[dW0, db0, dW1, db1, ...]`` from the output gradient ``d_out``."""
        grads = [_mm(d_out.mT, acts.last), d_out.sum(-2)]
        d_h = _mm(d_out.to(self.dtype), weights.compute[-1])
        for i in reversed(range(len(acts.hidden))):
            dp = _relu_grad(d_h, acts.hidden[i])
            inputs = acts.hidden[i - 1] if i else acts.inputs.to(self.dtype)
            grads[:0] = [_mm(dp.mT, inputs).float(), dp.sum(-2).float()]
            if i:
                d_h = _mm(dp, weights.compute[i])
        return grads

    def input_grad(
        self, acts: _Activations, d_out: torch.Tensor, weights: _Weights
    ) -> torch.Tensor:
        """Gradient with respect to the input from the output gradient ``d_out``."""
        d_h = _mm(d_out.to(self.dtype), weights.compute[-1])
        for i in reversed(range(len(acts.hidden))):
            d_h = _mm(_relu_grad(d_h, acts.hidden[i]), weights.compute[i])
        return d_h.float()


class FusedSACGradients:
    """Writes the SAC actor and critic gradients of one batch into the parameters' ``.grad``.

    It reads only the tensors and hyperparameters passed in: the losses of ``SACLoss(
    num_qvalue_nets=2, loss_function="l2", fixed_alpha=True)`` (no value network), for

    - an actor: a ReLU MLP ``obs → [loc, raw]`` (``2 × action_dim`` outputs) whose std is
      ``max(softplus(raw + scale_shift) + scale_min, scale_lb)``, its action
      ``mid + half·tanh(loc + std·ε)`` over ``[action_low, action_high]`` (the actor of
      :func:`~iwvi.planning.modules.make_sac_modules`, with its default constants);
    - twin ReLU-MLP critics ``[obs, action] → Q`` and their targets, each layer stacked over
      the two networks (``[2, out, in]``, ``[2, out]``), as ``SACLoss.qvalue_network_params``.

    The parameter tensors are used in place; :meth:`from_sac_loss` takes a ``SACLoss``'s.

    Args:
        actor_layers: ``[(weight, bias), ...]`` of the actor's linear layers, input first.
        critic_layers: the same for the stacked online critics.
        target_layers: the same for the stacked target critics.
        action_low: lower action bounds ``[action_dim]``.
        action_high: upper action bounds ``[action_dim]``.
        log_alpha: log of the (fixed) entropy temperature.
        gamma: discount factor.
        bf16: run the hidden-layer matmuls (forward and backward) in bfloat16.
        scale_shift: shift of the actor's std mapping (see above).
        scale_min: floor of the actor's std mapping.
        scale_lb: lower bound of the actor's std mapping.

    Example:
        >>> from iwvi.planning import action_bounds, make_sac_modules
        >>> from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
        >>> env = TaskFamilyEnv(ViscousPendulum())
        >>> nets = make_sac_modules(env, hidden=(8, 8))
        >>> loss = SACLoss(nets.actor, nets.qvalue, fixed_alpha=True, alpha_init=0.2,
        ...     loss_function="l2")
        >>> grads = FusedSACGradients.from_sac_loss(loss, *action_bounds(env.action_spec), 0.99)
        >>> batch = SACBatch(torch.zeros(5, 2), torch.zeros(5, 1), torch.ones(5),
        ...     torch.zeros(5, dtype=torch.bool), torch.zeros(5, 2))
        >>> sorted(grads(batch))
        ['loss_actor', 'loss_qvalue']
    """

    def __init__(
        self,
        actor_layers: Sequence[tuple[torch.Tensor, torch.Tensor]],
        critic_layers: Sequence[tuple[torch.Tensor, torch.Tensor]],
        target_layers: Sequence[tuple[torch.Tensor, torch.Tensor]],
        action_low: torch.Tensor,
        action_high: torch.Tensor,
        log_alpha: torch.Tensor | float,
        gamma: float,
        bf16: bool = False,
        scale_shift: float = SCALE_SHIFT,
        scale_min: float = SCALE_MIN,
        scale_lb: float = SCALE_LB,
    ) -> None:
        if len(actor_layers) < 2 or len(critic_layers) != len(target_layers):
            raise ValueError(
                f"{len(actor_layers)} actor, {len(critic_layers)} critic and "
                f"{len(target_layers)} target layers; expected >= 2 and as many targets"
            )
        for name, layers in (("critic_layers", critic_layers), ("target_layers", target_layers)):
            if any(w.dim() != 3 or w.shape[0] != 2 for w, _ in layers):
                raise ValueError(f"{name}: expected twin weights stacked as [2, out, in]")
        dtype = torch.bfloat16 if bf16 else torch.float32
        self.actor = _MLP(list(actor_layers), dtype)
        self.critic = _MLP(list(critic_layers), dtype)
        self.target = _MLP(list(target_layers), dtype)
        self.parameters = [
            p for net in (self.actor, self.critic) for layer in net.layers for p in layer
        ]
        self.scale_bias, self.scale_min, self.scale_lb = scale_shift, scale_min, scale_lb
        device = self.parameters[0].device
        low, high = (torch.as_tensor(x, device=device) for x in (action_low, action_high))
        self.mid, self.half = (high + low) / 2, (high - low) / 2
        self.log_half = self.half.log().sum()
        self.log_alpha = torch.as_tensor(log_alpha, device=device)
        self.gamma = float(gamma)
        self.tanh_lim = 1.0 - torch.finfo(torch.float32).resolution

    @classmethod
    def from_sac_loss(
        cls,
        loss_module: SACLoss,
        action_low: torch.Tensor,
        action_high: torch.Tensor,
        gamma: float,
        bf16: bool = False,
    ) -> FusedSACGradients:
        """The fused gradients of a ``SACLoss(num_qvalue_nets=2, loss_function="l2",
        fixed_alpha=True)`` without a value network, on the networks of
        :func:`~iwvi.planning.modules.make_sac_modules`: its public parameter tensordicts
        (``actor_network_params``, ``qvalue_network_params``,
        ``target_qvalue_network_params``) and ``log_alpha``."""
        if loss_module.loss_function != "l2" or not loss_module.fixed_alpha:
            raise ValueError(
                "FusedSACGradients needs SACLoss(loss_function='l2', fixed_alpha=True)"
            )
        if "loss_value" in loss_module.out_keys:
            raise ValueError("FusedSACGradients needs SACLoss(value_network=None)")
        actor_names = _linear_layers(loss_module.actor_network)
        critic_names = _linear_layers(loss_module.qvalue_network)
        return cls(
            _layer_params(loss_module.actor_network_params, actor_names),
            _layer_params(loss_module.qvalue_network_params, critic_names),
            _layer_params(loss_module.target_qvalue_network_params, critic_names),
            action_low,
            action_high,
            loss_module.log_alpha,
            gamma,
            bf16,
        )

    @torch.no_grad()
    def __call__(
        self, batch: SACBatch, noise: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """Sets ``.grad`` of the actor and Q-network parameters; returns the two losses.

        Args:
            batch: ``n`` transitions.
            noise: standard-normal reparameterisation noise ``[2, n, action_dim]``: row 0
                for the target's next action, row 1 for the actor loss's action (the order
                in which ``SACLoss`` draws them). Drawn with ``torch.randn`` if omitted.
        """
        if noise is None:
            noise = torch.randn(2, *batch.action.shape, device=batch.action.device)
        loss_actor, loss_q, grads = self._compute(*batch, noise)
        for p, g in zip(self.parameters, grads, strict=True):
            p.grad = g
        return {"loss_actor": loss_actor, "loss_qvalue": loss_q}

    def _compute(
        self,
        obs: torch.Tensor,
        act: torch.Tensor,
        rew: torch.Tensor,
        term: torch.Tensor,
        nobs: torch.Tensor,
        noise: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
        """``(loss_actor, loss_qvalue, grads)``, grads in the order of ``self.parameters``."""
        n, d, k = obs.shape[0], obs.shape[-1], act.shape[-1]
        alpha = self.log_alpha.exp()
        eps = noise.reshape(2 * n, k)
        actor_w, critic_w, target_w = (
            net.prepare() for net in (self.actor, self.critic, self.target)
        )

        # Actor on [s'; s]: next actions for the target, reparameterised actions for the loss.
        acts, out = self.actor.forward(torch.cat([nobs, obs]), actor_w)
        loc, raw = out[:, :k], out[:, k:]
        scale = (F.softplus(raw + self.scale_bias) + self.scale_min).clamp_min(self.scale_lb)
        u = loc + scale * eps
        tanh_u = u.tanh()
        t = tanh_u.clamp(-self.tanh_lim, self.tanh_lim)
        a = self.mid + self.half * t
        log_det = 2 * (math.log(2.0) - u - F.softplus(-2 * u))
        logp = (-0.5 * eps.square() - scale.log() - _LOG_SQRT_2PI - log_det).sum(-1)
        logp = logp - self.log_half

        # Soft Bellman target with the target Q-networks (bootstrap unless terminated).
        z_next = torch.cat([nobs, a[:n]], -1).expand(2, n, d + k)
        q_next = self.target.forward(z_next, target_w)[1].squeeze(-1)
        v_next = q_next.min(0).values - alpha * logp[:n]
        target = rew + self.gamma * (~term) * v_next

        # Both Q-networks on the data (s, a) and on the reparameterised actions (s, ã).
        acts_q, q = self.critic.forward(torch.cat([obs, act], -1).expand(2, n, d + k), critic_w)
        z_pi = torch.cat([obs, a[n:]], -1).expand(2, n, d + k)
        acts_pi, q_pi = self.critic.forward(z_pi, critic_w)
        td = q.squeeze(-1) - target
        min_q, argmin = q_pi.squeeze(-1).min(0)
        loss_q = td.square().sum(0).mean()
        loss_actor = (alpha * logp[n:] - min_q).mean()

        # Critic: weight grads from (s, a) only, as the actor loss sees detached Q-params.
        d_q = td.mul(2 / n).unsqueeze(-1)
        critic_grads = self.critic.param_grads(acts_q, d_q, critic_w)
        d_q_pi = F.one_hot(argmin, 2).mT.to(td).div_(-n).unsqueeze(-1)
        d_action = self.critic.input_grad(acts_pi, d_q_pi, critic_w).sum(0)[:, d:]

        # Actor: back through a = mid + half·tanh(loc + scale·eps) and log π(a|s).
        cur = slice(n, 2 * n)
        d_logp = alpha / n
        d_u = d_action * self.half * (1 - t[cur].square()) + d_logp * 2 * tanh_u[cur]
        d_scale = d_u * eps[cur] - d_logp / scale[cur]
        d_raw = d_scale * torch.sigmoid(raw[cur] + self.scale_bias)
        acts_cur = _Activations(acts.inputs[cur], [h[cur] for h in acts.hidden], acts.last[cur])
        actor_grads = self.actor.param_grads(acts_cur, torch.cat([d_u, d_raw], -1), actor_w)

        return loss_actor, loss_q, actor_grads + critic_grads
