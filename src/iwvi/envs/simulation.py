"""The simulation BAMDP: a batched TorchRL env over the learned model (the paper's Sect. IV;
docs/concepts.md, "The simulation BAMDP")."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from iwvi.models.bamdp import BAMDPModel
from iwvi.models.belief import BeliefUpdater
from iwvi.tasks.base import TaskFamily

__all__ = ["SimulationBAMDPEnv", "offline_state_bound"]


class SimulationBAMDPEnv(EnvBase):
    """The learned BAMDP as a batched TorchRL env whose observation is the augmented state.

    Reset draws, per sub-env, a task ``m`` uniformly among the offline tasks, its latent
    ``z ~ q_φ(·|D_m)`` (or ``z = μ_m`` with ``sample_z=False``), an initial state from the
    family's law, and the prior belief. A step clips the action to its bounds, samples
    ``Δs ~ P̂_θ(·|s, a, z)``, pays the family's known reward on the pre-step state minus
    ``penalty_coef × (penalty − penalty_shift)`` (when a penalty module is plugged in),
    updates the belief with the simulated transition, and truncates at the horizon. A state
    that leaves ``state_bound`` is clipped, ends the episode (``terminated``) and pays
    ``divergence_reward`` (the authors' divergence rule): as its reward
    (``divergence_mode="set"``) or added to
    the step's penalised reward (``"add"``, the authors' code).

    All per-env state — the task index, ``z``, the task's encoding ``(μ_m, log σ²_m)``, the
    belief (under ``"belief"``) and the step count — lives in the tensordict.

    Args:
        family: the task family (reward, initial law, action bounds, horizon).
        model: the fitted :class:`~iwvi.models.BAMDPModel` (only its decoder is used).
        task_loc: encoding means ``μ_m`` ``[M, z_dim]`` of the offline tasks.
        task_log_var: encoding log variances ``log σ²_m`` ``[M, z_dim]``.
        belief: a belief updater (``init_state``/``update``/``state_spec``).
        batch_size: ``[B]``.
        state_bound: ``[state_dim]`` bound on ``|s|`` (2× the largest ``|s|`` of the
            offline data); ``None`` disables the divergence rule.
        penalty: a TensorDictModule reading the step's tensordict (observation, action, z,
            task encoding, belief) and writing ``penalty_key`` ``[B, 1]``; ``None`` for none.
        penalty_coef: κ̃ (or λ) multiplying the penalty.
        penalty_shift: subtracted from the penalty before scaling (the authors: h̃_min, giving
            ``r − κ̃(û − h̃_min)``; 0: ``r − κ̃û``).
        divergence_reward: reward of a diverging step (``"set"``) or added to it (``"add"``).
        divergence_mode: ``"set"`` or ``"add"``.
        sample_z: draw ``z ~ q_m`` at reset (planning) or use ``z = μ_m`` (simulated data).
        task_assignment: ``[B]`` task index of every sub-env, fixed across resets (for
            per-task simulated data); ``None`` draws a task uniformly at each reset.

    Example:
        >>> from iwvi.models import BAMDPModel
        >>> from iwvi.models.belief import GridBelief
        >>> from iwvi.tasks import ViscousPendulum
        >>> model = BAMDPModel(2, 1)
        >>> belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1), grid_size=16)
        >>> env = SimulationBAMDPEnv(ViscousPendulum(), model, torch.zeros(5, 1), torch.zeros(5, 1),
        ...                          belief, batch_size=[4])
        >>> env.rollout(3)["next", "belief", "loc"].shape
        torch.Size([4, 3, 1])
    """

    def __init__(
        self,
        family: TaskFamily,
        model: BAMDPModel,
        task_loc: torch.Tensor,
        task_log_var: torch.Tensor,
        belief: BeliefUpdater,
        batch_size: Sequence[int] = (1,),
        state_bound: torch.Tensor | None = None,
        penalty: TensorDictModuleBase | None = None,
        penalty_coef: float = 0.0,
        divergence_reward: float = -200.0,
        sample_z: bool = True,
        task_assignment: torch.Tensor | None = None,
        penalty_key: str = "penalty",
        device: torch.device | str | None = None,
        penalty_shift: float = 0.0,
        divergence_mode: str = "set",
    ) -> None:
        if len(batch_size) != 1:
            raise ValueError(f"batch_size={list(batch_size)}; expected one dimension [B]")
        device = torch.device(device) if device is not None else task_loc.device
        super().__init__(device=device, batch_size=torch.Size(batch_size))
        if task_loc.dim() != 2 or task_loc.shape != task_log_var.shape:
            raise ValueError(
                f"task_loc {tuple(task_loc.shape)} and task_log_var {tuple(task_log_var.shape)} "
                "must both be [M, z_dim]"
            )
        if task_loc.shape[-1] != model.z_dim:
            raise ValueError(
                f"task_loc has z_dim {task_loc.shape[-1]}; the model has {model.z_dim}"
            )
        self.family, self.model, self.belief = family, model, belief
        self.task_loc = task_loc.to(device)
        self.task_log_var = task_log_var.to(device)
        self.state_bound = None if state_bound is None else state_bound.to(device)
        self.penalty, self.penalty_coef, self.penalty_key = (
            penalty,
            float(penalty_coef),
            penalty_key,
        )
        self.divergence_reward = float(divergence_reward)
        if divergence_mode not in ("set", "add"):
            raise ValueError(f"divergence_mode={divergence_mode!r}; expected 'set' or 'add'")
        self.divergence_mode, self.penalty_shift = divergence_mode, float(penalty_shift)
        self.sample_z = sample_z
        if task_assignment is not None:
            task_assignment = task_assignment.to(device, torch.int64)
            if task_assignment.shape != self.batch_size:
                raise ValueError(
                    f"task_assignment has shape {tuple(task_assignment.shape)}; "
                    f"expected {tuple(self.batch_size)}"
                )
            if task_assignment.min() < 0 or task_assignment.max() >= self.num_tasks:
                raise ValueError(f"task_assignment must index the {self.num_tasks} tasks")
        self.task_assignment = task_assignment
        self.rng = torch.Generator(device=device)
        # sub-env steps that diverged / whose prediction was not finite (device counters, read
        # by divergence_counts() only, so that a step never waits on the host)
        self._diverged_steps = torch.zeros((), dtype=torch.int64, device=device)
        self._nonfinite_steps = torch.zeros((), dtype=torch.int64, device=device)
        self._make_specs()

    def divergence_counts(self) -> dict[str, int]:
        """Sub-env steps so far that diverged (clipped, ended, punished), and those
        among them whose model prediction was not finite (NaN/inf: the state is kept)."""
        return {"diverged": int(self._diverged_steps), "non_finite": int(self._nonfinite_steps)}

    @property
    def num_tasks(self) -> int:
        return self.task_loc.shape[0]

    def _make_specs(self) -> None:
        bs, fam, dev, z_dim = self.batch_size, self.family, self.device, self.model.z_dim

        def vec(dim: int) -> Unbounded:
            return Unbounded(shape=(*bs, dim), device=dev)

        self.observation_spec = Composite(
            observation=vec(fam.state_dim),
            belief=self.belief.state_spec(bs).to(dev),
            z=vec(z_dim),
            task_loc=vec(z_dim),
            task_log_var=vec(z_dim),
            task_index=Unbounded(shape=bs, dtype=torch.int64, device=dev),
            step_count=Unbounded(shape=(*bs, 1), dtype=torch.int64, device=dev),
            shape=bs,
            device=dev,
        )
        self.action_spec = Bounded(
            low=fam.action_low.expand(*bs, fam.action_dim),
            high=fam.action_high.expand(*bs, fam.action_dim),
            shape=(*bs, fam.action_dim),
            device=dev,
        )
        self.reward_spec = Unbounded(shape=(*bs, 1), device=dev)
        flag = Categorical(2, shape=(*bs, 1), dtype=torch.bool, device=dev)
        self.full_done_spec = Composite(
            done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=bs, device=dev
        )

    def _set_seed(self, seed: int | None) -> None:
        self.rng.manual_seed(int(seed) if seed is not None else torch.seed())

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        bs, dev = self.batch_size, self.device
        if self.task_assignment is not None:
            task = self.task_assignment.clone()
        else:
            task = torch.randint(self.num_tasks, bs, generator=self.rng, device=dev)
        loc, log_var = self.task_loc[task], self.task_log_var[task]
        z = loc
        if self.sample_z:
            noise = torch.randn(loc.shape, generator=self.rng, device=dev)
            z = loc + noise * (0.5 * log_var).exp()
        zeros = torch.zeros((*bs, 1), dtype=torch.bool, device=dev)
        return TensorDict(
            observation=self.family.sample_initial_state(bs, self.rng),
            belief=self.belief.init_state(bs),
            z=z,
            task_loc=loc,
            task_log_var=log_var,
            task_index=task,
            step_count=torch.zeros((*bs, 1), dtype=torch.int64, device=dev),
            done=zeros,
            terminated=zeros.clone(),
            truncated=zeros.clone(),
            batch_size=bs,
            device=dev,
        )

    @torch.no_grad()
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        fam = self.family
        state = tensordict["observation"]
        action = fam.clip_action(tensordict["action"])
        z = tensordict["z"]
        loc, log_var = self.model.decoder(state, action, z)
        noise = torch.randn(loc.shape, generator=self.rng, device=self.device)
        next_state = state + loc + noise * (0.5 * log_var).exp()
        reward = fam.transition_reward(state, action, next_state).unsqueeze(-1)
        if self.penalty is not None and self.penalty_coef != 0.0:
            penalty = self.penalty(tensordict.copy().set("action", action)).get(self.penalty_key)
            if self.penalty_shift != 0.0:
                penalty = penalty - self.penalty_shift
            reward = reward - self.penalty_coef * penalty
        belief = self.belief.update(tensordict["belief"], state, action, next_state)
        step_count = tensordict["step_count"] + 1
        truncated = step_count >= fam.horizon
        # a non-finite model prediction always counts as a divergence (and keeps the old state)
        diverged = ~torch.isfinite(next_state).all(-1, keepdim=True)
        self._nonfinite_steps += diverged.sum()
        next_state = torch.where(diverged, state, next_state)
        if self.state_bound is not None:
            diverged = diverged | (next_state.abs() > self.state_bound).any(-1, keepdim=True)
            next_state = torch.maximum(
                torch.minimum(next_state, self.state_bound), -self.state_bound
            )
        self._diverged_steps += diverged.sum()
        if self.divergence_mode == "add":
            punished = reward + self.divergence_reward
        else:
            punished = torch.full_like(reward, self.divergence_reward)
        reward = torch.where(diverged, punished, reward)
        return TensorDict(
            observation=next_state,
            belief=belief,
            z=z,
            task_loc=tensordict["task_loc"],
            task_log_var=tensordict["task_log_var"],
            task_index=tensordict["task_index"],
            step_count=step_count,
            reward=reward,
            done=truncated | diverged,
            terminated=diverged,
            truncated=truncated & ~diverged,
            batch_size=self.batch_size,
            device=self.device,
        )


def offline_state_bound(data: TensorDictBase, factor: float = 2.0) -> torch.Tensor:
    """``factor`` × the largest ``|s|`` per state dim over an offline dataset (the bound of
    the divergence rule)."""
    states = torch.cat((data["observation"], data["next", "observation"]), 1)
    return factor * states.abs().flatten(0, -2).max(0).values
