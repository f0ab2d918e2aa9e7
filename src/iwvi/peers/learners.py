"""One gradient step of each peer, with TorchRL's own objectives: ``TD3BCLoss``,
``IQLLoss``, ``CQLLoss`` and ``BCLoss``, Adam, and ``SoftUpdate`` targets."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded
from torchrl.objectives import (
    BCLoss,
    CQLLoss,
    IQLLoss,
    LossModule,
    SoftUpdate,
    TD3BCLoss,
    ValueEstimators,
)

from iwvi.config.peer import PEER_ALGOS, PeerConfig
from iwvi.peers.nets import PeerNets

__all__ = ["PeerLearner"]


def _trainable(params) -> list[torch.Tensor]:
    """The tensors among ``params`` that gradients reach (not the constant input statistics,
    which are buffers)."""
    return [p for p in params if p.requires_grad]


class PeerLearner:
    """The loss, optimisers and target updates of one peer; :meth:`update` makes one
    gradient step on a minibatch of transitions (TorchRL's layout: ``observation``,
    ``action``, ``("next", "observation")``, ``("next", "reward")``, ``("next", "done")``,
    ``("next", "terminated")``, and any context keys the networks read).

    Args:
        algo: one of :data:`~iwvi.config.peer.PEER_ALGOS`.
        nets: its networks (:func:`~iwvi.peers.nets.make_peer_nets`).
        action_spec: the bounded action spec (TD3+BC's target noise is clipped to it).
        config: the learning rate and each algorithm's settings.
        gamma: the discount of the TD targets.
        bf16: the passes under bfloat16 autocast (the parameters, Adam's state and the
            targets stay float32).

    Example:
        >>> from tensordict import TensorDict
        >>> from iwvi.peers.nets import make_peer_nets
        >>> spec = Bounded(-1.0, 1.0, shape=(1,))
        >>> nets = make_peer_nets("bc", ["observation"], torch.randn(32, 2), spec, (8,))
        >>> learner = PeerLearner("bc", nets, spec, PeerConfig(), gamma=0.99)
        >>> batch = TensorDict(observation=torch.randn(16, 2), action=torch.rand(16, 1),
        ...     batch_size=[16])
        >>> sorted(learner.update(batch, step=1))
        ['loss_bc']
    """

    def __init__(
        self,
        algo: str,
        nets: PeerNets,
        action_spec: Bounded,
        config: PeerConfig,
        gamma: float,
        bf16: bool = False,
    ) -> None:
        if algo not in PEER_ALGOS:
            raise ValueError(f"algo={algo!r}; expected one of {PEER_ALGOS}")
        self.algo, self.nets, self.config, self.bf16 = algo, nets, config, bf16
        self.loss: LossModule = self._make_loss(action_spec)
        self.device_type = next(self.loss.parameters()).device.type
        if algo != "bc":
            self.loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
        self.target: SoftUpdate | None = None
        if algo == "td3bc":
            self.target = SoftUpdate(self.loss, eps=config.td3bc.target_polyak)
            self.actor_optim = torch.optim.Adam(
                _trainable(self.loss.actor_network_params.values(True, True)), lr=config.lr
            )
            self.critic_optim = torch.optim.Adam(
                _trainable(self.loss.qvalue_network_params.values(True, True)), lr=config.lr
            )
            self.optimizers = {"actor": self.actor_optim, "critic": self.critic_optim}
        else:
            if algo in ("iql", "cql"):
                tau = config.iql.tau if algo == "iql" else config.cql.tau
                self.target = SoftUpdate(self.loss, tau=tau)
            params = _trainable(self.loss.parameters())  # with CQL's α and α′
            self.optimizers = {"all": torch.optim.Adam(params, lr=config.lr)}

    def _make_loss(self, action_spec: Bounded) -> LossModule:
        nets, config = self.nets, self.config
        if self.algo == "td3bc":
            return TD3BCLoss(
                nets.actor,
                nets.qvalue,
                action_spec=action_spec,
                alpha=config.td3bc.alpha,
                policy_noise=config.td3bc.policy_noise,
                noise_clip=config.td3bc.noise_clip,
                loss_function="l2",
            )
        if self.algo == "iql":
            return IQLLoss(
                nets.actor,
                nets.qvalue,
                nets.value,
                loss_function="l2",
                temperature=config.iql.temperature,
                expectile=config.iql.expectile,
            )
        if self.algo == "cql":
            settings = config.cql
            return CQLLoss(
                nets.actor,
                nets.qvalue,
                action_spec=action_spec,
                loss_function="l2",
                temperature=settings.temperature,
                min_q_weight=settings.min_q_weight,
                deterministic_backup=False,
                num_random=settings.num_random,
                with_lagrange=True,
                lagrange_thresh=settings.lagrange_thresh,
            )
        return BCLoss(nets.actor, loss_function="l2")

    def update(self, batch: TensorDictBase, step: int) -> dict[str, torch.Tensor]:
        """One gradient step (``step`` counts from 1); the detached losses of the step."""
        with torch.autocast(self.device_type, torch.bfloat16, enabled=self.bf16):
            if self.algo == "td3bc":
                return self._td3bc_update(batch, step)
            return self._joint_update(batch, step)

    def _joint_update(self, batch: TensorDictBase, step: int) -> dict[str, torch.Tensor]:
        out = self.loss(batch)
        names = [k for k in out.keys() if k.startswith("loss_")]
        if self.algo == "cql":  # behaviour cloning replaces the actor loss at the start
            drop = "loss_actor" if step <= self.config.cql.bc_steps else "loss_actor_bc"
            names.remove(drop)
        total = sum(out[k] for k in names)
        optimizer = self.optimizers["all"]
        optimizer.zero_grad(set_to_none=True)
        total.backward()
        optimizer.step()
        if self.target is not None:
            self.target.step()
        return {k: out[k].detach() for k in names}

    def _td3bc_update(self, batch: TensorDictBase, step: int) -> dict[str, torch.Tensor]:
        q_loss, _ = self.loss.qvalue_loss(batch)
        self.critic_optim.zero_grad(set_to_none=True)
        q_loss.backward()
        self.critic_optim.step()
        losses = {"loss_qvalue": q_loss.detach()}
        if step % self.config.td3bc.policy_update_delay == 0:
            actor_loss, _ = self.loss.actor_loss(batch)
            self.actor_optim.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor_optim.step()
            self.target.step()
            losses["loss_actor"] = actor_loss.detach()
        return losses

    def state_dict(self) -> dict[str, Any]:
        """The loss module (networks, targets, temperatures) and the optimisers' states."""
        return {
            "loss": self.loss.state_dict(),
            "optimizers": {k: opt.state_dict() for k, opt in self.optimizers.items()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores a :meth:`state_dict`."""
        self.loss.load_state_dict(state["loss"])
        for name, optimizer in self.optimizers.items():
            optimizer.load_state_dict(state["optimizers"][name])
