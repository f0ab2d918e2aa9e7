"""Simulated occupancy data D̂_m of the current policy in each task's model (Algorithm 3, line 5)."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import ExplorationType, TransformedEnv, set_exploration_type

from iwvi.envs.simulation import SimulationBAMDPEnv
from iwvi.envs.stopping import GeometricStopping
from iwvi.models.bamdp import BAMDPModel
from iwvi.models.belief import BeliefUpdater
from iwvi.tasks.base import TaskFamily

__all__ = ["collect_simulated_occupancy"]


@torch.no_grad()
def collect_simulated_occupancy(
    family: TaskFamily,
    model: BAMDPModel,
    task_loc: torch.Tensor,
    task_log_var: torch.Tensor,
    belief: BeliefUpdater,
    policy: TensorDictModuleBase,
    num_transitions: int,
    gamma: float = 0.99,
    oversample: int = 4,
    state_bound: torch.Tensor | None = None,
    seed: int = 0,
) -> TensorDict:
    """Draws ``num_transitions`` samples of ``d̂^π_{θ, z=μ_m}(s, a)`` for every task ``m``.

    All tasks roll out together: ``oversample`` sub-envs per task, each with ``z = μ_m``, no
    penalty, the stochastic policy, and geometric stopping with probability ``1 − γ`` per
    step, for one horizon. That collects ``oversample × horizon`` (> 3N by default) occupancy
    samples per task, of which ``num_transitions`` are kept uniformly at random.

    Returns an ``[M, N]`` TensorDict with ``observation``, ``action``,
    ``("next", "observation")``, ``z`` and ``task_loc``.
    """
    num_tasks = task_loc.shape[0]
    steps = family.horizon
    if oversample * steps <= num_transitions:
        raise ValueError(
            f"oversample={oversample} × horizon {steps} must exceed num_transitions={num_transitions}"
        )
    device = task_loc.device
    generator = torch.Generator(device=device).manual_seed(seed)
    assignment = torch.arange(num_tasks, device=device).repeat(oversample)
    sim = SimulationBAMDPEnv(
        family,
        model,
        task_loc,
        task_log_var,
        belief,
        batch_size=[num_tasks * oversample],
        state_bound=state_bound,
        sample_z=False,
        task_assignment=assignment,
    )
    sim.set_seed(seed)
    env = TransformedEnv(sim, GeometricStopping(gamma, generator))
    with torch.random.fork_rng(devices=[]), set_exploration_type(ExplorationType.RANDOM):
        torch.manual_seed(seed)
        rollout = env.rollout(steps, policy, break_when_any_done=False)
    keys = ["observation", "action", ("next", "observation"), "z", "task_loc"]
    flat = rollout.select(*keys)  # [K*M, T]
    per_task = flat.reshape(oversample, num_tasks, steps).transpose(0, 1).reshape(num_tasks, -1)
    scores = torch.rand(per_task.batch_size, generator=generator, device=device)
    keep = scores.argsort(-1)[:, :num_transitions]
    index = torch.arange(num_tasks, device=device).unsqueeze(-1)
    return per_task[index, keep]
