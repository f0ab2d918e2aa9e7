"""Policy evaluation (Sect. V-A): a fixed policy's real vs model-predicted behaviour per task.

For every offline task ``m`` the target policy runs from one initial state in the real MDP
(the task's true parameters) and in the learned simulation MDP with ``z = μ_m`` (the
encoding of that task's offline data), ``samples`` stochastic model rollouts per task, all
tasks and samples in one batched env. The discounted returns of both give the prediction
error of the policy's value, per task: the number Figs. 1–2 of the paper show as pictures.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import ExplorationType, TransformedEnv, set_exploration_type

from iwvi.envs.bamdp import LearnedBAMDP, SimulatedReward
from iwvi.envs.belief_transform import BeliefTransform
from iwvi.envs.simulation import SimulationBAMDPEnv
from iwvi.evaluation.real import discounted_returns
from iwvi.tasks.base import TaskFamily
from iwvi.tasks.env import TaskFamilyEnv

__all__ = [
    "BehaviourPrediction",
    "mean_latent_env",
    "planned_return_error",
    "predict_behaviour",
    "real_behaviour",
]


@dataclass
class BehaviourPrediction:
    """Real and predicted trajectories of one policy on ``M`` tasks."""

    real: torch.Tensor
    """Real states ``[M, T + 1, state_dim]`` (initial state first)."""
    simulated: torch.Tensor
    """Predicted states ``[M, K, T + 1, state_dim]``, ``K`` model samples per task."""
    real_return: torch.Tensor
    """Discounted real return per task ``[M]``."""
    simulated_return: torch.Tensor
    """Discounted predicted return per task and sample ``[M, K]``."""

    def return_error(self) -> torch.Tensor:
        """Predicted (mean over samples) minus real discounted return, per task ``[M]``."""
        return self.simulated_return.mean(-1) - self.real_return

    def summary(self) -> dict[str, float | list[float]]:
        """JSON-ready: mean absolute, RMS and mean (signed) return error, and the per-task
        values."""
        error = self.return_error()
        return {
            "return_mae": float(error.abs().mean()),
            "return_rmse": float(error.square().mean().sqrt()),
            "return_bias": float(error.mean()),
            "real_return": self.real_return.tolist(),
            "predicted_return": self.simulated_return.mean(-1).tolist(),
        }


def _rollout_from(env, policy, initial_state: torch.Tensor, steps: int):
    """States ``[B, T + 1, S]`` and the family's rewards of ``(s_t, a_t, s_{t+1})`` ``[B, T]``."""
    td = env.reset()
    td["observation"] = initial_state.expand_as(td["observation"]).clone()
    rollout = env.rollout(steps, policy, tensordict=td, auto_reset=False, break_when_any_done=False)
    states = torch.cat([rollout["observation"][:, :1], rollout["next", "observation"]], 1)
    action = env.family.clip_action(rollout["action"])
    return states, env.family.transition_reward(states[:, :-1], action, states[:, 1:])


def mean_latent_env(
    bamdp: LearnedBAMDP, samples: int, reward: SimulatedReward | None = None
) -> SimulationBAMDPEnv:
    """The simulation MDP of each task with ``z = μ_m``, ``samples`` sub-envs per task
    (task-major: sub-env ``m · samples + k`` runs task ``m``), paying ``reward`` (``None``:
    the known reward and the divergence rule only).

    Example:
        >>> from iwvi.models import BAMDPModel
        >>> from iwvi.models.belief import GridBelief
        >>> from iwvi.tasks import ViscousPendulum
        >>> model = BAMDPModel(2, 1)
        >>> belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1))
        >>> bamdp = LearnedBAMDP(ViscousPendulum(), model, torch.zeros(3, 1), torch.zeros(3, 1), belief)
        >>> mean_latent_env(bamdp, samples=2).batch_size
        torch.Size([6])
    """
    num_tasks, device = bamdp.num_tasks, bamdp.task_loc.device
    return SimulationBAMDPEnv(
        bamdp,
        batch_size=[num_tasks * samples],
        reward=reward,
        sample_z=False,
        task_assignment=torch.arange(num_tasks, device=device).repeat_interleave(samples),
        device=device,
    )


@torch.no_grad()
def real_behaviour(
    family: TaskFamily,
    task_params: torch.Tensor,
    policy: TensorDictModuleBase,
    initial_state: torch.Tensor,
    steps: int | None = None,
    seed: int = 0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """States ``[M, T + 1, S]`` and rewards ``[M, T]`` of ``policy`` from ``initial_state``
    in the real MDP of each task (``task_params`` ``[M, param_dim]``), all in one env.

    Example:
        >>> from iwvi.evaluation.controllers import pendulum_swing_up_policy
        >>> from iwvi.tasks import ViscousPendulum
        >>> states, rewards = real_behaviour(ViscousPendulum(), torch.zeros(2, 1),
        ...     pendulum_swing_up_policy(), torch.tensor([3.14, 0.0]), steps=4)
        >>> states.shape, rewards.shape
        (torch.Size([2, 5, 2]), torch.Size([2, 4]))
    """
    steps = family.horizon if steps is None else steps
    device = task_params.device
    initial_state = torch.as_tensor(initial_state, dtype=torch.float32, device=device)
    env = TaskFamilyEnv(
        family, batch_size=[task_params.shape[0]], device=device, params=task_params
    )
    env.set_seed(seed)
    return _rollout_from(env, policy, initial_state, steps)


@torch.no_grad()
def predict_behaviour(
    bamdp: LearnedBAMDP,
    task_params: torch.Tensor,
    policy: TensorDictModuleBase,
    initial_state: torch.Tensor,
    samples: int = 8,
    steps: int | None = None,
    gamma: float = 0.99,
    seed: int = 0,
) -> BehaviourPrediction:
    """Rolls ``policy`` out from ``initial_state`` in each task's real and simulated MDP.

    Args:
        bamdp: the learned BAMDP (:class:`~iwvi.envs.LearnedBAMDP`): the family (real
            dynamics, reward, horizon), the fitted model, the tasks' encodings (``z = μ_m``),
            the simulation's belief (the policy may ignore it) and the state bound, which
            clips the predicted states (e.g. the offline data's
            :func:`~iwvi.envs.simulation.offline_state_bound`) so a diverging model stays
            finite.
        task_params: the same tasks' true parameters ``[M, param_dim]``.
        policy: reads the simulation env's keys (``observation`` at least), writes ``action``;
            it runs as called (use ``set_exploration_type`` for a stochastic actor).
        initial_state: ``[state_dim]``, the start of every rollout.
        samples: model rollouts per task.
        steps: rollout length (default: the family's horizon).
        gamma: discount of the returns.
        seed: seeds both envs.

    Both returns use the family's reward along the trajectory (no divergence reward: this
    is a prediction, not planning).

    Example:
        >>> from iwvi.evaluation.controllers import pendulum_swing_up_policy
        >>> from iwvi.models import BAMDPModel
        >>> from iwvi.models.belief import GridBelief
        >>> from iwvi.tasks import ViscousPendulum
        >>> family, model = ViscousPendulum(), BAMDPModel(2, 1)
        >>> belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1))
        >>> bamdp = LearnedBAMDP(family, model, torch.zeros(3, 1), torch.zeros(3, 1), belief)
        >>> out = predict_behaviour(bamdp, torch.zeros(3, 1), pendulum_swing_up_policy(),
        ...     torch.tensor([3.14, 0.0]), samples=2, steps=5)
        >>> out.real.shape, out.simulated.shape, out.return_error().shape
        (torch.Size([3, 6, 2]), torch.Size([3, 2, 6, 2]), torch.Size([3]))
    """
    family, num_tasks, device = bamdp.family, bamdp.num_tasks, bamdp.task_loc.device
    if task_params.shape[0] != num_tasks:
        raise ValueError(f"task_params has {task_params.shape[0]} tasks; task_loc has {num_tasks}")
    if samples < 1:
        raise ValueError(f"samples={samples}; expected >= 1")
    steps = family.horizon if steps is None else steps
    initial_state = torch.as_tensor(initial_state, dtype=torch.float32, device=device)
    if initial_state.shape != (family.state_dim,):
        raise ValueError(
            f"initial_state has shape {tuple(initial_state.shape)}; expected ({family.state_dim},)"
        )

    real, real_reward = real_behaviour(family, task_params, policy, initial_state, steps, seed)

    sim_env = mean_latent_env(bamdp, samples)
    sim_env.set_seed(seed)
    sim, sim_reward = _rollout_from(sim_env, policy, initial_state, steps)
    return BehaviourPrediction(
        real=real,
        simulated=sim.reshape(num_tasks, samples, *sim.shape[1:]),
        real_return=discounted_returns(real_reward, gamma),
        simulated_return=discounted_returns(sim_reward, gamma).reshape(num_tasks, samples),
    )


@torch.no_grad()
def planned_return_error(
    bamdp: LearnedBAMDP,
    task_params: torch.Tensor,
    policy: TensorDictModuleBase,
    gamma: float = 0.99,
    seed: int = 0,
) -> BehaviourPrediction:
    """How wrong the model is where a planned (belief-conditioned) policy goes: the policy's
    discounted return in each offline task's real BAMDP against the model's prediction of
    it (the simulation BAMDP with ``z = μ_m``), both with the online belief from β⁰ and from
    the same initial state (the real env's reset), the policy deterministic, one horizon.

    Both returns sum the family's reward ``r(s_t, a_t)`` (no penalty, no divergence
    reward: a prediction, not planning). ``task_params`` are the tasks' true parameters:
    an analysis, as the learner never reads them.

    Example:
        >>> from torchrl.envs.utils import RandomPolicy
        >>> from iwvi.models import BAMDPModel
        >>> from iwvi.models.belief import GridBelief
        >>> from iwvi.tasks import ViscousPendulum
        >>> family, model = ViscousPendulum(), BAMDPModel(2, 1)
        >>> belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1))
        >>> policy = RandomPolicy(TaskFamilyEnv(family, batch_size=[3]).action_spec)
        >>> bamdp = LearnedBAMDP(family, model, torch.zeros(3, 1), torch.zeros(3, 1), belief)
        >>> out = planned_return_error(bamdp, torch.zeros(3, 1), policy)
        >>> out.simulated_return.shape, sorted(out.summary())[:3]
        (torch.Size([3, 1]), ['predicted_return', 'real_return', 'return_bias'])
    """
    family, num_tasks, device = bamdp.family, bamdp.num_tasks, bamdp.task_loc.device
    if task_params.shape[0] != num_tasks:
        raise ValueError(f"task_params has {task_params.shape[0]} tasks; task_loc has {num_tasks}")
    with torch.random.fork_rng(devices=[]), set_exploration_type(ExplorationType.DETERMINISTIC):
        torch.manual_seed(seed)  # env construction may reseed the global stream: forked
        real_env = TaskFamilyEnv(family, batch_size=[num_tasks], device=device, params=task_params)
        real_env = TransformedEnv(real_env, BeliefTransform(bamdp.belief))
        sim_env = mean_latent_env(bamdp, 1)
        real_env.set_seed(seed)
        sim_env.set_seed(seed)
        start = real_env.reset()["observation"]
        real, real_reward = _rollout_from(real_env, policy, start, family.horizon)
        sim, sim_reward = _rollout_from(sim_env, policy, start, family.horizon)
    return BehaviourPrediction(
        real=real,
        simulated=sim.unsqueeze(1),
        real_return=discounted_returns(real_reward, gamma),
        simulated_return=discounted_returns(sim_reward, gamma).unsqueeze(1),
    )
