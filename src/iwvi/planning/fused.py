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
  survive bfloat16 rounding), the heads, the losses and the gradients stay float32;
- optionally (``compile=True``), the pass is compiled once with ``torch.compile``: inductor
  fuses its elementwise ops and casts between the matmuls and removes most of the per-op
  dispatch (docs/performance.md, "Compiled update").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torch import nn
from torchrl.objectives import SACLoss

from iwvi.planning.batch import SACBatch
from iwvi.planning.mlp_passes import Activations, StackedMLP, Weights
from iwvi.planning.modules import (
    ACTOR_STDS,
    LOG_STD_MAX,
    LOG_STD_MIN,
    SCALE_LB,
    SCALE_MIN,
    SCALE_SHIFT,
)

__all__ = ["FusedSACGradients"]

_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))


def _linear_layers(module: nn.Module) -> list[str]:
    return [name for name, sub in module.named_modules() if isinstance(sub, nn.Linear)]


def _layer_params(params: TensorDictBase, names: list[str]) -> list[tuple[torch.Tensor, ...]]:
    """``[(weight, bias), ...]`` for the given ``nn.Linear`` submodule names."""
    return [
        (params.get((*name.split("."), "weight")), params.get((*name.split("."), "bias")))
        for name in names
    ]


class FusedSACGradients:
    """Writes the SAC actor and critic gradients of one batch into the parameters' ``.grad``.

    It reads only the tensors and hyperparameters passed in: the losses of ``SACLoss(
    num_qvalue_nets=2, loss_function="l2", fixed_alpha=True)`` (no value network), for

    - an actor: a ReLU MLP ``obs → [loc, raw]`` (``2 × action_dim`` outputs) whose std is
      ``max(softplus(raw + scale_shift) + scale_min, scale_lb)`` (``actor_std="softplus"``)
      or ``exp(clamp(raw, -20, 2))`` (``"exp_clamp"``), its action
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
        actor_std: the actor's std mapping (see above).
        compile: compile the pass with ``torch.compile`` (static shapes; the first call of
            each batch shape compiles, in seconds; needs the C++ compiler inductor uses).
        bc_alpha: with ``bc_rows``, TD3+BC's behaviour term on the batch's first ``bc_rows``
            rows (the real transitions): the actor's loss adds
            ``mean|Q₁(s, a)| / bc_alpha · mean ‖π̄(s) − a‖²`` there, ``π̄(s) = mid +
            half·tanh(loc)`` and ``Q₁`` the first critic, both detached from the scale
            (:meth:`~iwvi.planning.update.SACUpdate.behaviour_grads` is the autograd
            reference). ``None``: SAC's actor loss alone.
        bc_rows: the rows the behaviour term reads.

    With ``between`` (:meth:`__call__`), the critics' gradients are written first and
    ``between()`` runs (an optimiser step of the critics: the critic-first order of the
    authors' SAC) before the actor's loss and gradients are computed with the critics as
    they are then.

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
        actor_std: str = "softplus",
        compile: bool = False,
        bc_alpha: float | None = None,
        bc_rows: int = 0,
    ) -> None:
        if (bc_alpha is None) != (bc_rows == 0):
            raise ValueError(f"bc_alpha={bc_alpha}, bc_rows={bc_rows}: expected both or neither")
        self.bc_alpha, self.bc_rows = bc_alpha, bc_rows
        if actor_std not in ACTOR_STDS:
            raise ValueError(f"actor_std={actor_std!r}; expected one of {ACTOR_STDS}")
        self.actor_std = actor_std
        if len(actor_layers) < 2 or len(critic_layers) != len(target_layers):
            raise ValueError(
                f"{len(actor_layers)} actor, {len(critic_layers)} critic and "
                f"{len(target_layers)} target layers; expected >= 2 and as many targets"
            )
        for name, layers in (("critic_layers", critic_layers), ("target_layers", target_layers)):
            if any(w.dim() != 3 or w.shape[0] != 2 for w, _ in layers):
                raise ValueError(f"{name}: expected twin weights stacked as [2, out, in]")
        dtype = torch.bfloat16 if bf16 else torch.float32
        self.actor = StackedMLP(list(actor_layers), dtype)
        self.critic = StackedMLP(list(critic_layers), dtype)
        self.target = StackedMLP(list(target_layers), dtype)
        self.actor_parameters = [p for layer in self.actor.layers for p in layer]
        self.critic_parameters = [p for layer in self.critic.layers for p in layer]
        self.parameters = self.actor_parameters + self.critic_parameters
        self.scale_bias, self.scale_min, self.scale_lb = scale_shift, scale_min, scale_lb
        device = self.parameters[0].device
        low, high = (torch.as_tensor(x, device=device) for x in (action_low, action_high))
        self.mid, self.half = (high + low) / 2, (high - low) / 2
        self.log_half = self.half.log().sum()
        self.log_alpha = torch.as_tensor(log_alpha, device=device)
        self.gamma = float(gamma)
        self.tanh_lim = 1.0 - torch.finfo(torch.float32).resolution
        self.compiled = compile
        passes = (self._joint_pass, self._critic_pass, self._actor_pass)
        if compile:
            passes = tuple(torch.compile(f, dynamic=False, fullgraph=True) for f in passes)
        self._joint, self._critic_first_half, self._actor_second_half = passes

    @classmethod
    def from_sac_loss(
        cls,
        loss_module: SACLoss,
        action_low: torch.Tensor,
        action_high: torch.Tensor,
        gamma: float,
        bf16: bool = False,
        actor_std: str = "softplus",
        compile: bool = False,
        bc_alpha: float | None = None,
        bc_rows: int = 0,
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
            actor_std=actor_std,
            compile=compile,
            bc_alpha=bc_alpha,
            bc_rows=bc_rows,
        )

    @torch.no_grad()
    def __call__(
        self,
        batch: SACBatch,
        noise: torch.Tensor | None = None,
        between: Callable[[], None] | None = None,
    ) -> dict[str, torch.Tensor]:
        """Sets ``.grad`` of the actor and Q-network parameters; returns the two losses (and
        ``loss_bc``, the behaviour term's squared error, with ``bc_alpha``).

        Args:
            batch: ``n`` transitions.
            noise: standard-normal reparameterisation noise ``[2, n, action_dim]``: row 0
                for the target's next action, row 1 for the actor loss's action (the order
                in which ``SACLoss`` draws them). Drawn with ``torch.randn`` if omitted.
            between: called after the critics' gradients are written and before the actor's
                are computed (then with the critics' parameters as ``between`` left them).
        """
        if noise is None:
            noise = torch.randn(2, *batch.action.shape, device=batch.action.device)
        if between is None:
            loss_q, (loss_actor, loss_bc), grads = self._joint(batch, noise)
            for p, g in zip(self.parameters, grads, strict=True):
                p.grad = g
        else:
            pass_, actor_w, loss_q, critic_grads = self._critic_first_half(batch, noise)
            for p, g in zip(self.critic_parameters, critic_grads, strict=True):
                p.grad = g
            between()  # the critics' parameters change here; the actor's pass reads them after
            (loss_actor, loss_bc), actor_grads = self._actor_second_half(batch, pass_, actor_w)
            for p, g in zip(self.actor_parameters, actor_grads, strict=True):
                p.grad = g
        losses = {"loss_actor": loss_actor, "loss_qvalue": loss_q}
        if self.bc_alpha is not None:
            losses["loss_bc"] = loss_bc
        return losses

    def _joint_pass(
        self, batch: SACBatch, noise: torch.Tensor
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor], list[torch.Tensor]]:
        """Both losses and every gradient (actor's, then critics') from the same networks."""
        actor_w, critic_w = self.actor.prepare(), self.critic.prepare()
        pass_ = self._actor_forward(batch.obs, batch.next_obs, noise, actor_w)
        loss_q, critic_grads = self._critic_part(batch, pass_, critic_w)
        actor_losses, actor_grads = self._actor_part(batch, pass_, critic_w, actor_w)
        return loss_q, actor_losses, actor_grads + critic_grads

    def _critic_pass(
        self, batch: SACBatch, noise: torch.Tensor
    ) -> tuple[_ActorPass, Weights, torch.Tensor, list[torch.Tensor]]:
        """The actor's forward (and the actor weights it used, which the critics' step leaves
        alone), ``loss_qvalue`` and the critics' gradients."""
        actor_w = self.actor.prepare()
        pass_ = self._actor_forward(batch.obs, batch.next_obs, noise, actor_w)
        return (pass_, actor_w, *self._critic_part(batch, pass_, self.critic.prepare()))

    def _actor_pass(
        self, batch: SACBatch, pass_: _ActorPass, actor_w: Weights
    ) -> tuple[tuple[torch.Tensor, torch.Tensor], list[torch.Tensor]]:
        """``loss_actor`` (and ``loss_bc``) and the actor's gradients, with the critics as
        they are now."""
        return self._actor_part(batch, pass_, self.critic.prepare(), actor_w)

    def _std(self, raw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The actor's std of its raw output, and the std's derivative in the raw output."""
        if self.actor_std == "softplus":
            scale = (F.softplus(raw + self.scale_bias) + self.scale_min).clamp_min(self.scale_lb)
            return scale, torch.sigmoid(raw + self.scale_bias)
        scale = raw.clamp(LOG_STD_MIN, LOG_STD_MAX).exp()
        inside = (raw > LOG_STD_MIN) & (raw < LOG_STD_MAX)
        return scale, scale * inside

    def _actor_forward(
        self, obs: torch.Tensor, nobs: torch.Tensor, noise: torch.Tensor, actor_w: Weights
    ) -> _ActorPass:
        """The actor on ``[s'; s]``: next actions for the target, reparameterised actions for
        the loss, their log-probabilities and what the backward pass needs."""
        n, k = obs.shape[0], noise.shape[-1]
        eps = noise.reshape(2 * n, k)
        acts, out = self.actor.forward(torch.cat([nobs, obs]), actor_w)
        loc, raw = out[:, :k], out[:, k:]
        scale, d_scale_d_raw = self._std(raw)
        u = loc + scale * eps
        tanh_u = u.tanh()
        t = tanh_u.clamp(-self.tanh_lim, self.tanh_lim)
        a = self.mid + self.half * t
        log_det = 2 * (math.log(2.0) - u - F.softplus(-2 * u))
        logp = (-0.5 * eps.square() - scale.log() - _LOG_SQRT_2PI - log_det).sum(-1)
        return _ActorPass(acts, loc, eps, scale, d_scale_d_raw, tanh_u, t, a, logp - self.log_half)

    def _critic_part(
        self, batch: SACBatch, pass_: _ActorPass, critic_w: Weights
    ) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """``loss_qvalue`` and the critics' gradients (from ``(s, a)`` only: the actor loss
        sees detached Q-parameters), against the soft Bellman target of the target critics
        (bootstrapped unless terminated)."""
        obs, act, rew, term, nobs = batch
        n, d, k = obs.shape[0], obs.shape[-1], act.shape[-1]
        alpha = self.log_alpha.exp()
        z_next = torch.cat([nobs, pass_.a[:n]], -1).expand(2, n, d + k)
        q_next = self.target.forward(z_next, self.target.prepare())[1].squeeze(-1)
        v_next = q_next.min(0).values - alpha * pass_.logp[:n]
        target = rew + self.gamma * (~term) * v_next
        acts_q, q = self.critic.forward(torch.cat([obs, act], -1).expand(2, n, d + k), critic_w)
        td = q.squeeze(-1) - target
        loss_q = td.square().sum(0).mean()
        return loss_q, self.critic.param_grads(acts_q, td.mul(2 / n).unsqueeze(-1), critic_w)

    def _actor_part(
        self, batch: SACBatch, pass_: _ActorPass, critic_w: Weights, actor_w: Weights
    ) -> tuple[tuple[torch.Tensor, torch.Tensor], list[torch.Tensor]]:
        """``(loss_actor, loss_bc)`` and the actor's gradients: back through both critics on
        ``(s, ã)``, ``a = mid + half·tanh(loc + scale·eps)`` and ``log π(a|s)``, plus the
        behaviour term's through ``loc`` (``loss_bc`` is 0 without one)."""
        obs = batch.obs
        n, d = obs.shape[0], obs.shape[-1]
        k = pass_.a.shape[-1]
        alpha = self.log_alpha.exp()
        cur = slice(n, 2 * n)
        z_pi = torch.cat([obs, pass_.a[cur]], -1).expand(2, n, d + k)
        acts_pi, q_pi = self.critic.forward(z_pi, critic_w)
        min_q, argmin = q_pi.squeeze(-1).min(0)
        loss_actor = (alpha * pass_.logp[cur] - min_q).mean()
        d_q_pi = F.one_hot(argmin, 2).mT.to(q_pi).div_(-n).unsqueeze(-1)
        d_action = self.critic.input_grad(acts_pi, d_q_pi, critic_w).sum(0)[:, d:]
        d_logp = alpha / n
        t, tanh_u = pass_.t[cur], pass_.tanh_u[cur]
        d_u = d_action * self.half * (1 - t.square()) + d_logp * 2 * tanh_u
        d_scale = d_u * pass_.eps[cur] - d_logp / pass_.scale[cur]
        d_raw = d_scale * pass_.d_scale_d_raw[cur]
        loss_bc = torch.zeros((), device=obs.device)
        if self.bc_alpha is not None:
            loss_bc, d_loc = self._behaviour_part(batch, pass_.loc[n : n + self.bc_rows], critic_w)
            d_u = torch.cat([d_u[: self.bc_rows] + d_loc, d_u[self.bc_rows :]])
        acts = pass_.acts
        acts_cur = Activations(acts.inputs[cur], [h[cur] for h in acts.hidden], acts.last[cur])
        d_out = torch.cat([d_u, d_raw], -1)
        return (loss_actor, loss_bc), self.actor.param_grads(acts_cur, d_out, actor_w)

    def _behaviour_part(
        self, batch: SACBatch, loc: torch.Tensor, critic_w: Weights
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The behaviour term's squared error on the first ``bc_rows`` rows and its gradient
        in the actor's ``loc`` there (scaled by ``mean|Q₁(s, a)| / bc_alpha``)."""
        r = self.bc_rows
        obs, action = batch.obs[:r], batch.action[:r]
        q = self.critic.forward(torch.cat([obs, action], -1).expand(2, r, -1), critic_w)[1]
        coef = q[0].abs().mean() / self.bc_alpha
        tanh_loc = loc.tanh()
        error = self.mid + self.half * tanh_loc - action
        loss_bc = error.square().sum(-1).mean()
        d_loc = coef * (2.0 / r) * error * self.half * (1 - tanh_loc.square())
        return loss_bc, d_loc


class _ActorPass(NamedTuple):
    """The actor's forward on ``[s'; s]`` (rows ``:n`` next states, ``n:`` states)."""

    acts: Activations
    loc: torch.Tensor
    eps: torch.Tensor
    scale: torch.Tensor
    d_scale_d_raw: torch.Tensor
    tanh_u: torch.Tensor
    t: torch.Tensor
    a: torch.Tensor
    logp: torch.Tensor
