"""The simulation BAMDP: a batched TorchRL env over the learned model (the paper's Sect. IV;
docs/concepts.md, "The simulation BAMDP")."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from iwvi.envs.bamdp import LearnedBAMDP, SimulatedReward
from iwvi.envs.branching import OfflineStarts

__all__ = ["SimulationBAMDPEnv", "offline_state_bound"]


class SimulationBAMDPEnv(EnvBase):
    """The learned BAMDP as a batched TorchRL env whose observation is the augmented state.

    Reset draws, per sub-env, a task ``m`` uniformly among the offline tasks, its latent
    ``z ~ q_φ(·|D_m)`` (or ``z = μ_m`` with ``sample_z=False``), an initial state from the
    family's law, and the prior belief. A step clips the action to its bounds, samples
    ``Δs ~ P̂_θ(·|s, a, z)``, pays the family's known reward of the transition minus
    ``coef × (penalty − shift)`` (:class:`~iwvi.envs.SimulatedReward`, when a penalty module
    is plugged in), updates the belief with the simulated transition, and truncates at the
    horizon. With ``starts`` (:class:`~iwvi.envs.branching.OfflineStarts`), a reset instead
    branches from an offline state drawn uniformly, in the task it was collected in, with the
    belief of its episode's prefix, and ``rollout_length`` steps truncate the rollout (the
    critic bootstraps there; docs/concepts.md, "A model that knows where it is wrong"). A
    state that leaves the bound is clipped, ends the episode (``terminated``) and pays the
    divergence reward (the authors' divergence rule): as its reward
    (``divergence_mode="set"``) or added to the step's penalised reward (``"add"``). A step
    the reward's cut-off ends (the model is unsure there) is terminated too and pays the
    cut-off reward.

    All per-env state — the task index, ``z``, the task's encoding ``(μ_m, log σ²_m)``, the
    belief (under ``"belief"``) and the step count — lives in the tensordict.

    Args:
        bamdp: the learned BAMDP (:class:`~iwvi.envs.LearnedBAMDP`: family, model, task
            encodings, belief, state bound).
        batch_size: ``[B]``.
        reward: the penalty and divergence rule (:class:`~iwvi.envs.SimulatedReward`;
            ``None``: no penalty, the default divergence rule).
        sample_z: draw ``z ~ q_m`` at reset (planning) or use ``z = μ_m`` (simulated data).
        task_assignment: ``[B]`` task index of every sub-env, fixed across resets (for
            per-task simulated data); ``None`` draws a task uniformly at each reset.
        device: where the env lives (``None``: the encodings' device).
        starts: branch every episode from one of these offline states (``None``: the
            family's initial law and the prior belief). Not with ``task_assignment``.
        rollout_length: steps before truncation (``None``: the family's horizon).

    Example:
        >>> from iwvi.envs import LearnedBAMDP
        >>> from iwvi.models import BAMDPModel
        >>> from iwvi.models.belief import GridBelief
        >>> from iwvi.tasks import ViscousPendulum
        >>> model = BAMDPModel(2, 1)
        >>> belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1), grid_size=16)
        >>> bamdp = LearnedBAMDP(ViscousPendulum(), model, torch.zeros(5, 1), torch.zeros(5, 1),
        ...     belief)
        >>> env = SimulationBAMDPEnv(bamdp, batch_size=[4])
        >>> env.rollout(3)["next", "belief", "loc"].shape
        torch.Size([4, 3, 1])
    """

    def __init__(
        self,
        bamdp: LearnedBAMDP,
        batch_size: Sequence[int] = (1,),
        reward: SimulatedReward | None = None,
        sample_z: bool = True,
        task_assignment: torch.Tensor | None = None,
        device: torch.device | str | None = None,
        starts: OfflineStarts | None = None,
        rollout_length: int | None = None,
    ) -> None:
        if len(batch_size) != 1:
            raise ValueError(f"batch_size={list(batch_size)}; expected one dimension [B]")
        device = torch.device(device) if device is not None else bamdp.task_loc.device
        super().__init__(device=device, batch_size=torch.Size(batch_size))
        self.bamdp = bamdp
        self.family, self.model, self.belief = bamdp.family, bamdp.model, bamdp.belief
        self.task_loc = bamdp.task_loc.to(device)
        self.task_log_var = bamdp.task_log_var.to(device)
        bound = bamdp.state_bound
        self.state_bound = None if bound is None else bound.to(device)
        self.reward = reward if reward is not None else SimulatedReward()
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
        if starts is not None:
            if task_assignment is not None:
                raise ValueError("starts and task_assignment exclude each other")
            if len(starts) == 0 or int(starts.task_index.max()) >= self.num_tasks:
                raise ValueError(f"starts must be non-empty and index the {self.num_tasks} tasks")
            starts = starts.to(device)
        self.starts = starts
        if rollout_length is not None and rollout_length < 1:
            raise ValueError(f"rollout_length={rollout_length}; expected >= 1 or None")
        self.horizon = int(rollout_length) if rollout_length is not None else bamdp.family.horizon
        self.rng = torch.Generator(device=device)
        # sub-env steps that diverged / whose prediction was not finite (device counters, read
        # by divergence_counts() only, so that a step never waits on the host)
        self._diverged_steps = torch.zeros((), dtype=torch.int64, device=device)
        self._nonfinite_steps = torch.zeros((), dtype=torch.int64, device=device)
        self._cut_steps = torch.zeros((), dtype=torch.int64, device=device)
        self._make_specs()

    @property
    def penalty(self) -> TensorDictModuleBase | None:
        """The penalty module of :attr:`reward` (``None``: none)."""
        return self.reward.penalty

    def divergence_counts(self) -> dict[str, int]:
        """Sub-env steps so far that diverged (clipped, ended, punished), those among them
        whose model prediction was not finite (NaN/inf: the state is kept), and those the
        reward's cut-off ended (``cut``)."""
        return {
            "diverged": int(self._diverged_steps),
            "non_finite": int(self._nonfinite_steps),
            "cut": int(self._cut_steps),
        }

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
        if self.starts is not None:
            start = torch.randint(len(self.starts), bs, generator=self.rng, device=dev)
            task = self.starts.task_index[start]
        elif self.task_assignment is not None:
            task = self.task_assignment.clone()
        else:
            task = torch.randint(self.num_tasks, bs, generator=self.rng, device=dev)
        loc, log_var = self.task_loc[task], self.task_log_var[task]
        z = loc
        if self.sample_z:
            noise = torch.randn(loc.shape, generator=self.rng, device=dev)
            z = loc + noise * (0.5 * log_var).exp()
        zeros = torch.zeros((*bs, 1), dtype=torch.bool, device=dev)
        if self.starts is not None:
            observation, belief = self.starts.observation[start], self.starts.belief[start]
        else:
            observation = self.family.sample_initial_state(bs, self.rng)
            belief = self.belief.init_state(bs)
        return TensorDict(
            observation=observation,
            belief=belief,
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
        paid, cut = self.reward, None
        if paid.penalised or paid.cuts:
            cost, cut = paid.step_payment(tensordict.copy().set("action", action))
            reward = reward - cost
        belief = self.belief.update(tensordict["belief"], state, action, next_state)
        step_count = tensordict["step_count"] + 1
        truncated = step_count >= self.horizon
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
        if paid.divergence_mode == "add":
            punished = reward + paid.divergence_reward
        else:
            punished = torch.full_like(reward, paid.divergence_reward)
        reward = torch.where(diverged, punished, reward)
        terminated = diverged
        if cut is not None:  # the model is unsure here: the episode ends at its worst value
            cut = cut & ~diverged
            self._cut_steps += cut.sum()
            reward = torch.where(cut, torch.full_like(reward, paid.cutoff_reward), reward)
            terminated = diverged | cut
        return TensorDict(
            observation=next_state,
            belief=belief,
            z=z,
            task_loc=tensordict["task_loc"],
            task_log_var=tensordict["task_log_var"],
            task_index=tensordict["task_index"],
            step_count=step_count,
            reward=reward,
            done=truncated | terminated,
            terminated=terminated,
            truncated=truncated & ~terminated,
            batch_size=self.batch_size,
            device=self.device,
        )


def offline_state_bound(data: TensorDictBase, factor: float = 2.0) -> torch.Tensor:
    """``factor`` × the largest ``|s|`` per state dim over an offline dataset (the bound of
    the divergence rule)."""
    states = torch.cat((data["observation"], data["next", "observation"]), 1)
    return factor * states.abs().flatten(0, -2).max(0).values
