"""Simulated occupancy data D̂_m of the current policy in each task's model (Algorithm 3, line 5)."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import ExplorationType, TransformedEnv, set_exploration_type

from iwvi.envs.bamdp import LearnedBAMDP
from iwvi.envs.simulation import SimulationBAMDPEnv
from iwvi.envs.stopping import GeometricStopping

__all__ = ["OCCUPANCY_SCHEMES", "collect_simulated_occupancy"]

OCCUPANCY_SCHEMES = ("window", "episodes")
_KEYS = ["observation", "action", ("next", "observation"), "z", "task_loc", "step_count"]


@torch.no_grad()
def collect_simulated_occupancy(
    bamdp: LearnedBAMDP,
    policy: TensorDictModuleBase,
    num_transitions: int,
    gamma: float = 0.99,
    oversample: int = 4,
    seed: int = 0,
    scheme: str = "window",
    envs_per_task: int | None = None,
    first_start: str = "initial_law",
) -> TensorDict:
    """Draws ``num_transitions`` samples of ``d̂^π_{θ, z=μ_m}(s, a)`` for every task ``m``.

    All tasks of ``bamdp`` (:class:`~iwvi.envs.LearnedBAMDP`) roll out together in one
    batched :class:`~iwvi.envs.SimulationBAMDPEnv`, each
    sub-env with ``z = μ_m``, no penalty and the stochastic policy; every episode stops with
    probability ``1 − gamma`` after each step (:class:`~iwvi.envs.GeometricStopping`), at the
    horizon, or when it diverges, and the sub-env then restarts from the family's initial law.

    ``scheme="window"`` (the default): ``oversample`` sub-envs per task run one horizon-long
    window each, and ``num_transitions`` of the ``oversample × horizon`` samples are kept
    uniformly at random. Samples late in the window come from restarted episodes cut by the
    window's end, so early steps are over-represented (γ = 0.99, horizon 200: mean step index
    56.1 and 37% of samples before step 30, against 68.1 and 30% for the occupancy).

    ``scheme="episodes"`` (the authors' code): restarted episodes are collected per task until
    more than ``oversample × num_transitions`` samples are in, whole episodes only, then
    ``num_transitions`` of them are kept uniformly at random. The sample at step ``t`` of an
    episode then has probability ``∝ γ^t`` for ``t < horizon`` (the truncated discounted
    occupancy). Batched: ``envs_per_task`` (default ``oversample``) sub-envs per task run
    ``T = oversample·N // envs_per_task + horizon`` steps; a task's episodes are taken in the
    order of their start step (ties by sub-env) while fewer than ``oversample·N + 1`` samples
    are in. An episode's inclusion depends only on the episodes before it, not on its own
    length, and every included episode started at or before step ``T − horizon``, so it is
    complete.

    ``first_start="rest"`` starts the first episode of each task's first sub-env at the
    family's ``rest_state`` (the authors' code, whose one env per task then starts its first
    episode there: ``envs_per_task=1``); every other episode starts from the initial law.

    Returns an ``[M, N]`` TensorDict with ``observation``, ``action``,
    ``("next", "observation")``, ``z``, ``task_loc`` and ``step_count`` (the step index of the
    sample in its episode, ``[M, N, 1]``).

    Example:
        >>> from iwvi.envs import LearnedBAMDP
        >>> from iwvi.models import BAMDPModel
        >>> from iwvi.models.belief import GridBelief
        >>> from iwvi.tasks import ViscousPendulum
        >>> from tensordict.nn import TensorDictModule
        >>> model = BAMDPModel(2, 1)
        >>> belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1), grid_size=8)
        >>> still = TensorDictModule(lambda s: 0 * s[..., :1], ["observation"], ["action"])
        >>> bamdp = LearnedBAMDP(ViscousPendulum(), model, torch.zeros(3, 1), torch.zeros(3, 1),
        ...     belief)
        >>> d = collect_simulated_occupancy(bamdp, still, num_transitions=5, scheme="episodes")
        >>> d.batch_size
        torch.Size([3, 5])
    """
    if scheme not in OCCUPANCY_SCHEMES:
        raise ValueError(f"scheme={scheme!r}; expected one of {OCCUPANCY_SCHEMES}")
    if oversample < 1:
        raise ValueError(f"oversample={oversample}; expected >= 1")
    if first_start not in ("initial_law", "rest"):
        raise ValueError(f"first_start={first_start!r}; expected 'initial_law' or 'rest'")
    family = bamdp.family
    if first_start == "rest" and family.rest_state is None:
        raise ValueError(f"first_start='rest': the family {family.name!r} has no rest_state")
    horizon = family.horizon
    if scheme == "window":
        if envs_per_task is not None:
            raise ValueError("envs_per_task is for scheme='episodes'; 'window' uses oversample")
        if oversample * horizon <= num_transitions:
            raise ValueError(
                f"oversample={oversample} × horizon {horizon} must exceed "
                f"num_transitions={num_transitions}"
            )
        envs, steps = oversample, horizon
    else:
        envs = oversample if envs_per_task is None else envs_per_task
        if envs < 1:
            raise ValueError(f"envs_per_task={envs_per_task}; expected >= 1 or None")
        steps = oversample * num_transitions // envs + horizon
    num_tasks, device = bamdp.num_tasks, bamdp.task_loc.device
    generator = torch.Generator(device=device).manual_seed(seed)
    sim = SimulationBAMDPEnv(
        bamdp,
        batch_size=[num_tasks * envs],
        sample_z=False,
        task_assignment=torch.arange(num_tasks, device=device).repeat(envs),
    )
    sim.set_seed(seed)
    env = TransformedEnv(sim, GeometricStopping(gamma, generator))
    with torch.random.fork_rng(devices=[]), set_exploration_type(ExplorationType.RANDOM):
        torch.manual_seed(seed)
        if first_start == "rest":
            start = env.reset()
            rest = torch.as_tensor(family.rest_state, device=device)
            start["observation"][:num_tasks] = rest.to(start["observation"].dtype)
            rollout = env.rollout(
                steps, policy, tensordict=start, auto_reset=False, break_when_any_done=False
            )
        else:
            rollout = env.rollout(steps, policy, break_when_any_done=False)
    # sub-env b = k·M + m runs task m; regroup as [M, K·T] (sub-env-major, then time)
    per_task = rollout.select(*_KEYS).reshape(envs, num_tasks, steps).transpose(0, 1)
    per_task = per_task.reshape(num_tasks, -1)
    scores = torch.rand(per_task.batch_size, generator=generator, device=device)
    if scheme == "episodes":
        included = _first_episodes(rollout["step_count"], envs, oversample * num_transitions)
        scores = scores.masked_fill(~included, 2.0)  # scores are in [0, 1): excluded go last
    keep = scores.argsort(-1)[:, :num_transitions]
    index = torch.arange(num_tasks, device=device).unsqueeze(-1)
    return per_task[index, keep]


def _first_episodes(step_count: torch.Tensor, envs: int, target: int) -> torch.Tensor:
    """``[M, K·T]`` mask of the samples of each task's first episodes, in the order of their
    start step (ties by sub-env), taken while at most ``target`` samples are in."""
    steps = step_count.shape[1]
    step = step_count.squeeze(-1)  # [K·M, T]: step index of each sample in its episode
    start = torch.arange(steps, device=step.device) - step
    sub_env = torch.arange(envs, device=step.device).repeat_interleave(step.shape[0] // envs)
    key = start * envs + sub_env.unsqueeze(-1)  # one value per episode of a task
    num_tasks = step.shape[0] // envs
    key = key.reshape(envs, num_tasks, steps).transpose(0, 1).reshape(num_tasks, -1)
    sorted_key, order = key.sort(dim=-1, stable=True)
    position = torch.arange(sorted_key.shape[-1], device=key.device).expand_as(sorted_key)
    first = torch.ones_like(sorted_key, dtype=torch.bool)
    first[:, 1:] = sorted_key[:, 1:] != sorted_key[:, :-1]
    # samples collected before the episode of each sample = position of its first sample
    before = torch.where(first, position, torch.zeros_like(position)).cummax(-1).values
    return torch.empty_like(first).scatter_(-1, order, before <= target)
