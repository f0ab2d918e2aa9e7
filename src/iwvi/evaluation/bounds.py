"""Reference policies for reading a result as a fraction of the gap: random and oracle."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import torch
from torchrl.envs.utils import RandomPolicy

from iwvi.evaluation.real import evaluate_in_real_bamdp
from iwvi.planning import ObjectiveEstimator, SACConfig, SACPlanner
from iwvi.tasks.base import TaskFamily
from iwvi.tasks.env import TaskFamilyEnv

__all__ = ["ORACLE_OBS_KEYS", "evaluate_bounds", "oracle_objective", "train_oracle"]

ORACLE_OBS_KEYS = ("observation", "task_params")
"""The oracle sees the state and the true task parameters."""


def train_oracle(
    family: TaskFamily,
    sac: SACConfig,
    progress: bool = True,
    logger=None,
    device="cpu",
    gamma: float = 0.99,
    seed: int = 0,
    objective: ObjectiveEstimator | None = None,
    resume: Mapping[str, Any] | None = None,
    checkpoint: Callable[[dict[str, Any]], None] | None = None,
    checkpoint_every: int = 0,
    update_threads: int = 1,
) -> SACPlanner:
    """SAC in the real task family with the true parameters appended to the state; with
    ``objective`` (and ``sac.check_every``), its best checked iterate by that estimate.

    ``checkpoint(progress)`` is called every ``checkpoint_every`` transitions; passing that
    progress back as ``resume`` continues the training there
    (:meth:`~iwvi.planning.SACPlanner.load_phase_state`). ``update_threads``: torch threads
    of its gradient updates."""
    env = TaskFamilyEnv(family, batch_size=[sac.num_envs or 1], device=device)
    planner = SACPlanner(
        env,
        sac,
        obs_keys=ORACLE_OBS_KEYS,
        logger=logger,
        objective=objective,
        log_prefix="oracle/sac",
        gamma=gamma,
        seed=seed,
        update_threads=update_threads,
    )
    if resume is not None:
        planner.load_phase_state(resume)
    planner.train(progress=progress, checkpoint=checkpoint, checkpoint_every=checkpoint_every)
    return planner


def oracle_objective(
    family: TaskFamily, episodes: int, gamma: float, seed: int, device="cpu"
) -> ObjectiveEstimator:
    """The oracle's training objective: its discounted return on ``episodes`` real episodes
    whose tasks and starts come from ``seed`` (pick one apart from the evaluation's).

    Example:
        >>> from iwvi.tasks import ViscousPendulum
        >>> oracle_objective(ViscousPendulum(), episodes=4, gamma=0.99, seed=1).num_episodes
        4
    """
    env = TaskFamilyEnv(family, batch_size=[episodes], device=device)
    return ObjectiveEstimator(env, gamma, seed=seed)


def evaluate_bounds(
    family: TaskFamily,
    eval_kwargs: dict[str, Any],
    random: bool = True,
    oracle_sac: SACConfig | None = None,
    progress: bool = True,
    device="cpu",
    objective: ObjectiveEstimator | None = None,
    **oracle_training: Any,
) -> dict[str, dict]:
    """Evaluates a uniform-random policy and (with ``oracle_sac``) a trained oracle.

    ``eval_kwargs`` go to :func:`~iwvi.evaluation.evaluate_in_real_bamdp` (same tasks as the
    methods: the same ``num_tasks`` and ``seed``). With ``objective``
    (:func:`oracle_objective`) the oracle keeps its best checked iterate and the result
    records its checks (``oracle["checks"]``, ``oracle["kept_transitions"]``) and how long it
    trained (``oracle["trained_transitions"]``, below the budget where its patience ended it).
    ``oracle_training`` (``resume``, ``checkpoint``, ``checkpoint_every``,
    ``update_threads``) goes to :func:`train_oracle`.

    Example:
        >>> from iwvi.tasks import ViscousPendulum
        >>> out = evaluate_bounds(ViscousPendulum(), {"num_tasks": 3, "seed": 0})
        >>> sorted(out), len(out["random"]["per_task"])
        (['random'], 3)
    """
    bounds: dict[str, dict] = {}
    num_tasks = eval_kwargs.get("num_tasks", 100)
    if random:
        env = TaskFamilyEnv(family, batch_size=[num_tasks], device=device)
        policy = RandomPolicy(env.action_spec)
        bounds["random"] = evaluate_in_real_bamdp(family, policy, **eval_kwargs).summary()
    if oracle_sac is not None:
        seed, gamma = int(torch.randint(2**31 - 1, ())), eval_kwargs.get("gamma", 0.99)
        oracle = train_oracle(
            family,
            oracle_sac,
            progress,
            device=device,
            gamma=gamma,
            seed=seed,
            objective=objective,
            **oracle_training,
        )
        bounds["oracle"] = evaluate_in_real_bamdp(family, oracle.policy, **eval_kwargs).summary()
        if oracle.kept_check is not None:
            bounds["oracle"]["checks"] = [check._asdict() for check in oracle.checks]
            bounds["oracle"]["kept_transitions"] = oracle.kept_check.transitions
            bounds["oracle"]["trained_transitions"] = oracle.transitions  # < budget: patience
    return bounds
