"""Cost of the objective checks (best-iterate selection) as a share of a planning phase.

One short SAC phase in the pendulum simulation BAMDP (untrained model, the default grid
belief, the trainer's shapes: B = 8 envs, 256×256 networks, the fused update, the policy
reading (s, μ_b, log σ²_b)) runs twice from the same seed: without checks and with a check
every third of the phase (an :class:`~iwvi.planning.ObjectiveEstimator` over
``--episodes`` simulated episodes of 200 steps). The extra thread time per check and the
planning time per transition give the share of the checks in a default phase
(``SACConfig().total_transitions`` with ``SACConfig().check_every``), printed beside the
directly measured share of the short phase (which checks far more often).

    python -m benchmarks.bench_objective [--transitions 768 --episodes 200]
"""

from __future__ import annotations

import argparse
import time

import torch

from benchmarks.common import peak_rss_mb, setup
from iwvi.config import BeliefConfig, ObjectiveConfig
from iwvi.envs import LearnedBAMDP, SimulationBAMDPEnv
from iwvi.models import BAMDPModel
from iwvi.planning import ObjectiveEstimator, SACConfig, SACPlanner, stratified_tasks
from iwvi.tasks import ViscousPendulum
from iwvi.trainers.builders import make_belief

OBS_KEYS = ("observation", ("belief", "loc"), ("belief", "log_var"))
NUM_TASKS = 80


def sim_env(model: BAMDPModel, batch: int) -> SimulationBAMDPEnv:
    family = ViscousPendulum()
    gen = torch.Generator().manual_seed(0)
    loc, log_var = torch.randn(NUM_TASKS, 1, generator=gen), torch.full((NUM_TASKS, 1), -6.0)
    belief = make_belief(BeliefConfig(), model.decoder, torch.zeros(1), torch.zeros(1), 200)
    tasks = stratified_tasks(batch, NUM_TASKS) if batch > 8 else None
    bamdp = LearnedBAMDP(family, model, loc, log_var, belief, torch.tensor([300.0, 40.0]))
    return SimulationBAMDPEnv(bamdp, batch_size=[batch], task_assignment=tasks)


def phase_seconds(
    model: BAMDPModel, transitions: int, warmup: int, objective: ObjectiveEstimator | None
) -> tuple[float, int]:
    """Thread seconds of the learning part of a phase, and its number of checks."""
    cfg = SACConfig(
        num_envs=8,
        warmup_transitions=warmup,
        total_transitions=warmup + transitions,
        check_every=transitions // 3,
    )
    planner = SACPlanner(sim_env(model, 8), cfg, obs_keys=OBS_KEYS, objective=objective)
    planner.train(warmup, progress=False)  # the warm-up: not timed, no checks (no updates)
    start = time.thread_time()
    planner.train(transitions, progress=False)
    return time.thread_time() - start, len(planner.checks)


def main(argv: list[str] | None = None) -> dict[str, float]:
    """Runs the benchmark, prints the rows and returns the measured figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--transitions", type=int, default=768)
    parser.add_argument("--episodes", type=int, default=ObjectiveConfig().episodes)
    args = parser.parse_args(argv)
    setup()
    torch.manual_seed(0)
    model = BAMDPModel(2, 1)
    estimator = ObjectiveEstimator(sim_env(model, args.episodes), gamma=0.99)
    warmup = 256
    plain, _ = phase_seconds(model, args.transitions, warmup, None)
    checked, checks = phase_seconds(model, args.transitions, warmup, estimator)
    # the warm planner's phase checks its start, then every transitions // 3 (3 more)
    per_check = max(checked - plain, 0.0) / checks
    per_transition = plain / args.transitions
    default = SACConfig()
    default_checks = default.total_transitions // default.check_every + 1
    default_phase = default.total_transitions * per_transition
    share = default_checks * per_check / default_phase
    out = {
        "phase_s": plain,
        "phase_with_checks_s": checked,
        "checks": checks,
        "seconds_per_check": per_check,
        "planning_s_per_transition": per_transition,
        "measured_share": (checked - plain) / plain,
        "default_checks": default_checks,
        "default_share": share,
    }
    print(f"\nobjective checks: {args.episodes} episodes x 200 steps; SAC phase B=8, 256x256")
    print(
        f"phase of {args.transitions} transitions: {plain:.1f} s without checks, "
        f"{checked:.1f} s with {checks} checks ({out['measured_share']:.1%} more)"
    )
    print(f"one check: {per_check:.2f} s; planning: {1 / per_transition:.1f} transitions/s")
    print(
        f"default phase ({default.total_transitions} transitions, a check every "
        f"{default.check_every}: {default_checks} checks): checks cost {share:.2%} of it"
    )
    return out


def table_rows(result: dict[str, float]) -> list[dict]:
    """One row: the checks' share of a default planning phase (lower is better)."""
    return [
        {
            "figure": "objective checks, share of a default SAC phase",
            "ours": result["default_checks"] * result["seconds_per_check"],
            "baseline": SACConfig().total_transitions * result["planning_s_per_transition"],
            "baseline_is": "the phase's planning time (s), same run without checks",
            "ratio": result["default_share"],
            "peak_rss_mb": peak_rss_mb(),
        }
    ]


if __name__ == "__main__":
    main()
