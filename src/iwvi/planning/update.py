"""SAC gradient steps on replay samples: the fused pass or TorchRL's ``SACLoss`` + autograd,
then Adam and ``SoftUpdate``, in as many threads as the updates are given."""

from __future__ import annotations

import os
import shutil
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.data import ReplayBuffer
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type
from torchrl.objectives import SACLoss, SoftUpdate

from iwvi.config.sac import COMPILE_MIN_UPDATES, SACConfig
from iwvi.planning.batch import SACBatch, native_bf16
from iwvi.planning.fused import FusedSACGradients
from iwvi.planning.modules import (
    action_bounds,
    make_sac_loss,
    make_sac_modules,
    make_sac_optimizer,
    resolve_angle_dims,
)
from iwvi.utils.threads import torch_threads

__all__ = ["SACUpdate", "compile_fused", "describe_updates"]


def compile_fused(config: SACConfig, device: torch.device, bf16: bool) -> bool:
    """Whether the fused pass of ``config`` on ``device`` (in bfloat16 where ``bf16``) is
    compiled: never off the CPU (CUDA replays a graph instead) or without
    ``update="fused"``; ``config.compile`` where set; else only a bfloat16 pass (where the
    compiled pass was measured faster: 1.30×, against 1.06× and 0.62× in float32 on the two
    CPUs of docs/performance.md, "Compiled update") of a phase of at least
    :data:`~iwvi.config.sac.COMPILE_MIN_UPDATES` updates, with the C++ compiler inductor
    calls (``$CXX``, else ``g++``) on ``PATH``.

    Example:
        >>> compile_fused(SACConfig(total_transitions=1_000), torch.device("cpu"), True)
        False
    """
    if config.update != "fused" or device.type != "cpu":
        return False
    if config.compile is not None:
        return config.compile
    has_compiler = shutil.which(os.environ.get("CXX", "g++")) is not None
    return bf16 and config.num_updates >= COMPILE_MIN_UPDATES and has_compiler


def describe_updates(bf16: bool, compiled: bool) -> str:
    """How a phase's SAC updates ran, for logs and benchmark tables.

    Example:
        >>> describe_updates(True, True), describe_updates(False, False)
        ('bf16, compiled', 'fp32')
    """
    return ("bf16" if bf16 else "fp32") + (", compiled" if compiled else "")


def replay_layout(
    config: SACConfig,
    transitions: TensorDictBase | None,
    keys: Sequence[NestedKey],
    device: torch.device,
) -> TensorDictBase | None:
    """The real transitions of ``config.real_ratio``'s batches: ``transitions`` reduced to the
    replay's ``keys``, on ``device`` (``None`` when the ratio is 0); a clear error if they
    are missing or lack a key.

    Example:
        >>> from tensordict import TensorDict
        >>> real = TensorDict(a=torch.zeros(3), b=torch.ones(3), batch_size=[3])
        >>> list(replay_layout(SACConfig(real_ratio=0.5), real, ["a"], "cpu").keys())
        ['a']
    """
    if config.real_ratio == 0:
        return None
    if transitions is None:
        raise ValueError(f"SACConfig.real_ratio={config.real_ratio} needs real_transitions")
    present = set(transitions.keys(True, True))
    missing = [key for key in keys if unravel_key(key) not in present]
    if missing or transitions.batch_dims != 1 or len(transitions) == 0:
        raise ValueError(
            f"real_transitions must be a non-empty [P] tensordict with {list(keys)}; "
            f"missing {missing}"
        )
    return transitions.select(*keys).to(device)


def draw_batches(
    replay_buffer: ReplayBuffer,
    num_updates: int,
    batch_size: int,
    real: TensorDictBase | None = None,
    real_batch: int = 0,
) -> TensorDictBase:
    """``[num_updates, batch_size]`` transitions, one row per gradient step: its first
    ``real_batch`` drawn uniformly from ``real`` (with replacement, from torch's global RNG,
    as the replay's sampler), the rest from ``replay_buffer``; with the keys of ``real``.

    Example:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> replay = TensorDictReplayBuffer(storage=LazyTensorStorage(8))
        >>> _ = replay.extend(TensorDict(x=torch.zeros(8, 1), batch_size=[8]))
        >>> real = TensorDict(x=torch.ones(5, 1), batch_size=[5])
        >>> draw_batches(replay, 3, 4, real, real_batch=1)["x"].sum(1).flatten().tolist()
        [1.0, 1.0, 1.0]
    """
    simulated = batch_size - real_batch
    batch = replay_buffer.sample(num_updates * simulated).reshape(num_updates, simulated)
    if real is None or real_batch == 0:
        return batch
    index = torch.randint(len(real), (num_updates, real_batch), device=real.device)
    return torch.cat((real[index], batch.select(*real.keys(True, True))), 1)


class SACUpdate:
    """``update(replay_buffer, n, threads)``: ``n`` gradient steps on one replay draw.

    Args:
        loss_module: the ``SACLoss`` (its networks, shared with the optimiser).
        optimizer: Adam over actor and critics.
        target_updater: ``SoftUpdate`` of the target critics.
        fused: the fused gradients (:class:`~iwvi.planning.FusedSACGradients`), or ``None``
            for ``SACLoss`` + autograd.
        features: the observation features of actor and critics (``None``: raw).
        obs_keys: the observation entries, concatenated.
        action_key: where the action is.
        batch_size: transitions per step.
        bf16: whether ``fused`` runs its hidden layers in bfloat16 (``fused.compiled`` says
            whether its pass is compiled).
        critic_first: step the critics before the actor's loss is computed (the authors'
            order) instead of one step on both losses of the same networks.
        graphed: capture the fused update as a CUDA graph (CUDA only; its Adam must be
            ``capturable``) after three eager warm-up updates, then replay it.
        bc_alpha: behaviour regularisation of the actor on each batch's real rows
            (:meth:`behaviour_grads`; inside the fused pass where there is one, built with
            the same ``bc_alpha``); ``None``: SAC's actor loss alone.

    Example:
        >>> from iwvi.planning import SACConfig
        >>> from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
        >>> env = TaskFamilyEnv(ViscousPendulum(), batch_size=[2])
        >>> update = SACUpdate.build(env, SACConfig(hidden=(8,)), ["observation"], None, 0.99)
        >>> update.bf16 in (True, False), update.fused is not None
        (True, True)
    """

    def __init__(
        self,
        loss_module: SACLoss,
        optimizer: torch.optim.Optimizer,
        target_updater: SoftUpdate,
        fused: FusedSACGradients | None,
        features: nn.Module | None,
        obs_keys: Sequence[NestedKey],
        action_key: NestedKey,
        batch_size: int,
        bf16: bool = False,
        critic_first: bool = False,
        graphed: bool = False,
        bc_alpha: float | None = None,
    ) -> None:
        if fused is not None and fused.bc_alpha != bc_alpha:
            raise ValueError(f"bc_alpha={bc_alpha}, but the fused pass has {fused.bc_alpha}")
        self.bc_alpha = bc_alpha
        self.loss_module, self.optimizer = loss_module, optimizer
        self.target_updater, self.fused, self.features = target_updater, fused, features
        self.obs_keys, self.action_key = list(obs_keys), action_key
        self.batch_size, self.bf16, self.critic_first = batch_size, bf16, critic_first
        self.graphed = graphed
        self._graph: torch.cuda.CUDAGraph | None = None
        self._static: tuple[SACBatch, dict[str, torch.Tensor]] | None = None
        self._eager_left = 3  # CUDA graphs: warm-up updates before the capture
        self.actor_parameters = list(loss_module.actor_network_params.values(True, True))
        self.critic_parameters = list(loss_module.qvalue_network_params.values(True, True))

    @classmethod
    def build(
        cls,
        env: EnvBase,
        config: SACConfig,
        obs_keys: Sequence[NestedKey],
        angle_dims: Sequence[int] | None,
        gamma: float,
        action_key: NestedKey = "action",
    ) -> SACUpdate:
        """The networks of ``config`` for ``env`` (:func:`~iwvi.planning.make_sac_modules`),
        their ``SACLoss``, Adam, ``SoftUpdate`` and, with ``config.update="fused"``, the fused
        gradients in the precision ``config.bf16`` resolves to, on ``env.device``, compiled
        where :func:`compile_fused` says so."""
        device = torch.device(env.device if env.device is not None else "cpu")
        angles = resolve_angle_dims(env, config.angle_features, angle_dims)
        nets = make_sac_modules(
            env,
            obs_keys,
            config.hidden,
            action_key,
            angles,
            config.angle_turns,
            actor_std=config.actor_std,
            init=config.init,
        )
        loss = make_sac_loss(nets, env.action_spec_unbatched, config.alpha, gamma, device)
        updater = SoftUpdate(loss, tau=config.tau)
        fused = config.update == "fused"
        critic_first = config.update_order == "critic_first"
        graphed = config.cuda_graph and device.type == "cuda" and fused and not critic_first
        lrs = config.actor_lr, config.critic_lr
        optimizer = make_sac_optimizer(loss, *lrs, fused=fused, capturable=graphed)
        bf16 = fused and (native_bf16(device) if config.bf16 is None else config.bf16)
        low, high = action_bounds(env.action_spec)
        grads = None
        if fused:
            grads = FusedSACGradients.from_sac_loss(
                loss,
                low,
                high,
                gamma,
                bf16,
                config.actor_std,
                compile_fused(config, device, bf16),
                config.bc_alpha,
                config.real_batch if config.bc_alpha is not None else 0,
            )
        return cls(
            loss,
            optimizer,
            updater,
            grads,
            nets.features,
            obs_keys,
            action_key,
            config.batch_size,
            bf16,
            critic_first,
            graphed,
            config.bc_alpha,
        )

    def __call__(
        self,
        replay_buffer: ReplayBuffer,
        num_updates: int,
        threads: int = 1,
        real: TensorDictBase | None = None,
        real_batch: int = 0,
    ) -> dict[str, torch.Tensor]:
        """Takes ``num_updates`` steps, each on ``real_batch`` transitions of ``real`` and the
        rest of its batch from ``replay_buffer`` (:func:`draw_batches`); returns the mean
        ``loss_actor`` and ``loss_qvalue`` (and ``loss_bc`` with ``bc_alpha``; device tensors,
        not synced)."""
        if self.bc_alpha is not None and not real_batch:
            raise ValueError("bc_alpha needs real transitions in every batch (real_batch > 0)")
        if self.fused is not None and self.fused.bc_rows not in (0, real_batch):
            raise ValueError(
                f"real_batch={real_batch}, but the fused pass's behaviour term reads the first "
                f"{self.fused.bc_rows} rows"
            )
        batch = draw_batches(replay_buffer, num_updates, self.batch_size, real, real_batch)
        if self.fused is not None:
            batches = SACBatch.from_tensordict(batch, self.obs_keys, self.action_key)
            if self.features is not None:
                batches = batches._replace(
                    obs=self.features(batches.obs), next_obs=self.features(batches.next_obs)
                )
        total: dict[str, torch.Tensor] = {}
        between = self.step_critics if self.critic_first else None
        with torch_threads(threads):
            for i in range(num_updates):
                if self.graphed:
                    losses = self.graphed_step(SACBatch(*(x[i] for x in batches)))
                elif self.fused is not None:
                    losses = self.fused(SACBatch(*(x[i] for x in batches)), between=between)
                else:
                    losses = self.sacloss_backward(batch[i])
                if self.bc_alpha is not None and self.fused is None:
                    losses["loss_bc"] = self.behaviour_grads(batch[i, :real_batch])
                if not self.graphed:
                    self.optimizer.step()  # after step_critics: the actor's step alone
                    self.target_updater.step()
                for key, value in losses.items():
                    total[key] = total[key] + value if key in total else value
        return {key: value / num_updates for key, value in total.items()}

    def behaviour_grads(self, real: TensorDictBase) -> torch.Tensor:
        """Adds to the actor's gradients those of TD3+BC's behaviour term (Fujimoto & Gu,
        2021) on the real rows ``real``: ``mean|Q(s, a)| / bc_alpha · mean ‖π̄(s) − a‖²``,
        with ``π̄(s)`` the actor's deterministic action (its ``TanhNormal``'s
        ``deterministic_sample``: the tanh of its mean, in the action bounds) and ``Q`` the
        first critic, detached. TD3+BC scales the Q term by
        ``bc_alpha / mean|Q|`` and leaves the squared error alone; scaling the squared error
        instead keeps SAC's actor loss as it is and the same balance between the two. Returns
        the squared error (detached). The ``SACLoss`` path's term, and the reference of the
        fused pass's."""
        loss = self.loss_module
        with torch.no_grad(), loss.qvalue_network_params[0].to_module(loss.qvalue_network):
            q_scale = loss.qvalue_network(real.clone(False))["state_action_value"].abs().mean()
        with set_exploration_type(ExplorationType.DETERMINISTIC):  # the actor's own parameters
            mean_action = loss.actor_network(real.exclude(self.action_key))[self.action_key]
        error = (mean_action - real[self.action_key]).square().sum(-1).mean()
        (q_scale / self.bc_alpha * error).backward()
        return error.detach()

    @property
    def compiled(self) -> bool:
        """Whether the fused pass runs compiled (:func:`compile_fused`)."""
        return self.fused is not None and self.fused.compiled

    @property
    def captured(self) -> bool:
        """Whether the update has been captured as a CUDA graph (and is now replayed)."""
        return self._graph is not None

    def _fused_step(self, batch: SACBatch) -> dict[str, torch.Tensor]:
        losses = self.fused(batch)
        self.optimizer.step()
        self.target_updater.step()
        return losses

    def graphed_step(self, batch: SACBatch) -> dict[str, torch.Tensor]:
        """One fused update through a CUDA graph: the first calls run eagerly on a side
        stream (the warm-up a capture needs), the next captures the update on static copies
        of the batch (its noise drawn inside the graph), and every call from then on copies
        its batch in and replays the graph."""
        if self._graph is None and self._eager_left > 0:
            self._eager_left -= 1
            side = torch.cuda.Stream()
            side.wait_stream(torch.cuda.current_stream())
            with torch.cuda.stream(side):
                losses = self._fused_step(batch)
            torch.cuda.current_stream().wait_stream(side)
            return losses
        if self._graph is None:
            static = SACBatch(*(x.clone() for x in batch))
            self._graph = torch.cuda.CUDAGraph()
            with torch.cuda.graph(self._graph):
                out = self._fused_step(static)
            self._static = (static, out)
        static, out = self._static
        for target, value in zip(static, batch, strict=True):
            target.copy_(value)
        self._graph.replay()
        return {key: value.clone() for key, value in out.items()}

    def step_critics(self) -> None:
        """One optimiser step of the critics alone (the actor's gradients of an earlier
        step are dropped first), then the critics' gradients cleared."""
        for parameter in self.actor_parameters:
            parameter.grad = None
        self.optimizer.step()
        for parameter in self.critic_parameters:
            parameter.grad = None

    def sacloss_backward(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        """The reference path: ``SACLoss`` on one batch and autograd's gradients (with
        ``critic_first``, the critic loss's gradients and step first, then the actor loss's
        gradients of a second ``SACLoss`` pass)."""
        self.optimizer.zero_grad(set_to_none=True)
        out = self.loss_module(batch).select("loss_actor", "loss_qvalue")
        if not self.critic_first:
            (out["loss_actor"] + out["loss_qvalue"]).backward()
            return {key: value.detach() for key, value in out.items()}
        out["loss_qvalue"].backward()
        self.step_critics()
        self.optimizer.zero_grad(set_to_none=True)
        actor = self.loss_module(batch)["loss_actor"]
        actor.backward()
        return {"loss_actor": actor.detach(), "loss_qvalue": out["loss_qvalue"].detach()}
