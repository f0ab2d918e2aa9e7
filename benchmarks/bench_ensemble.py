"""The ensemble BAMDP model's cost, side by side in one run, on HalfCheetah's shapes (17 state
dims, 6 actions, z_dim 2, decoder hidden 200, the grid belief, B = 8 envs, 256×256 SAC).

- Planning: transitions/s of a planning phase's learning part with ``model.ensemble=7``, the
  disagreement penalty and the cut-off, against ``K = 1`` with û (the ratio is K = 7 / K = 1:
  the target is ≥ 0.75); and with rollouts branched from the data plus half the batch real,
  against full-horizon rollouts from the initial law; and the same with TD3+BC's behaviour
  term on the real rows (``sac.bc_alpha``), against it without.
- Model fit: seconds per VAE epoch and per step of the members' fit, measured here, then a
  run's model fits with and without the members at its counts (``--epochs``: the first VAE
  fit's epochs, 2,433 on HalfCheetah seed 0; ``--refits`` weighted fits of
  ``--refit-epochs`` epochs, 5 × 100; the members' ``model.ensemble_steps`` and
  ``ensemble_refit_steps``). The ratio is with / without (the target is ≤ 2).

Planning blocks are interleaved between the three ways and the best block of each is kept.

    python -m benchmarks.bench_ensemble [--transitions 1000] [--blocks 3] [--epochs 2433]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from benchmarks.common import comparison_row, print_table, setup
from iwvi.config import BeliefConfig, FitConfig, ModelConfig
from iwvi.data import split_tasks
from iwvi.envs import (
    LearnedBAMDP,
    SimulatedReward,
    SimulationBAMDPEnv,
    offline_starts,
    offline_transitions,
    prefix_beliefs,
)
from iwvi.models import BAMDPModel
from iwvi.models.ensemble import EnsembleSignal
from iwvi.planning import SACConfig, SACPlanner
from iwvi.tasks import make_family
from iwvi.trainers.builders import make_belief
from iwvi.trainers.context import POLICY_OBS_KEYS
from iwvi.trainers.model_fit import fit_members, fit_vae

TASKS, STEPS, Z_DIM, HIDDEN = 100, 200, 2, 200


def offline_data(family, generator: torch.Generator) -> TensorDict:
    """HalfCheetah-shaped offline data (random numbers: the cost does not depend on them)."""
    shape = (TASKS, STEPS)
    state = torch.randn(*shape, family.state_dim, generator=generator)
    action = torch.rand(*shape, family.action_dim, generator=generator) * 2 - 1
    done = torch.zeros(*shape, 1, dtype=torch.bool)
    done[:, -1] = True
    return TensorDict(
        {
            "observation": state,
            "action": action,
            ("next", "observation"): state + 0.1 * torch.randn(state.shape, generator=generator),
            ("next", "reward"): torch.zeros(*shape, 1),
            ("next", "done"): done,
        },
        batch_size=shape,
    )


def model_of(family, ensemble: int) -> BAMDPModel:
    torch.manual_seed(0)
    config = ModelConfig(z_dim=Z_DIM, decoder_hidden=HIDDEN, ensemble=ensemble)
    return BAMDPModel(family.state_dim, family.action_dim, config, family.angle_dims)


def planner_of(family, data, ensemble: int, branched: bool, bc: bool = False) -> SACPlanner:
    model = model_of(family, ensemble)
    zero = torch.zeros(Z_DIM)
    belief = make_belief(BeliefConfig(), model.decoder, zero, zero, family.horizon)
    loc = torch.randn(TASKS, Z_DIM, generator=torch.Generator().manual_seed(1))
    bamdp = LearnedBAMDP(family, model, loc, torch.full((TASKS, Z_DIM), -6.0), belief)
    if ensemble > 1:
        signal = TensorDictModule(
            EnsembleSignal(model, "disagreement"), ["observation", "action", "z"], ["signal"]
        )
        reward = SimulatedReward(
            signal, 1e-3, key="signal", cutoff=signal, cutoff_threshold=1e9, cutoff_reward=-1.0
        )
    else:  # û's shape: a small MLP of (s, a, z, μ, log σ²)
        from iwvi.models.conditioned import PenaltyModel

        reward = SimulatedReward(PenaltyModel(family.state_dim, family.action_dim, Z_DIM), 1e-3)
    starts = offline_starts(belief, data) if branched else None
    env = SimulationBAMDPEnv(
        bamdp, [8], reward, starts=starts, rollout_length=5 if branched else None
    )
    real = offline_transitions(family, data, prefix_beliefs(belief, data)) if branched else None
    config = SACConfig(
        num_envs=8,
        real_ratio=0.5 if branched else 0.0,
        bc_alpha=2.5 if bc else None,
        bf16=False,
    )
    return SACPlanner(env, config, obs_keys=POLICY_OBS_KEYS, real_transitions=real)


def phase_rate(planner: SACPlanner, transitions: int) -> float:
    """Transitions/s of ``transitions`` more of a planning phase's learning part."""
    start = time.perf_counter()
    planner.train(transitions, progress=False)
    return transitions / (time.perf_counter() - start)


def best_rates(planners: dict[str, SACPlanner], transitions: int, blocks: int) -> dict[str, float]:
    """Each planner's best rate over ``blocks`` blocks, interleaved (the machine is shared;
    the best block is the least disturbed), after an untimed warm-up of 512 transitions."""
    for planner in planners.values():
        planner.config = dataclasses.replace(planner.config, warmup_transitions=512)
        planner.train(512, progress=False)
    best = dict.fromkeys(planners, 0.0)
    for _ in range(blocks):
        for name, planner in planners.items():
            best[name] = max(best[name], phase_rate(planner, transitions))
    return best


def fit_seconds(family, data, epochs: int, member_steps: int) -> tuple[float, float]:
    """Seconds per VAE epoch and per step of the six members' refit."""
    train, valid = split_tasks(data, 20)
    model = model_of(family, 7)
    fit = FitConfig(max_epochs=epochs, patience=epochs, tasks_per_step=4)
    start = time.perf_counter()
    fit_vae(model, train, valid, fit, progress=False)
    per_epoch = (time.perf_counter() - start) / epochs
    start = time.perf_counter()
    fit_members(model, train, torch.zeros(train.batch_size[0], Z_DIM), member_steps, seed=0)
    return per_epoch, (time.perf_counter() - start) / member_steps


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--transitions", type=int, default=1000)
    parser.add_argument("--blocks", type=int, default=3)
    parser.add_argument("--epochs", type=int, default=2433)
    parser.add_argument("--member-steps", type=int, default=ModelConfig().ensemble_steps)
    parser.add_argument("--refit-steps", type=int, default=ModelConfig().ensemble_refit_steps)
    parser.add_argument("--refits", type=int, default=5, help="weighted refits of a run")
    parser.add_argument("--refit-epochs", type=int, default=100)
    parser.add_argument("--timed-epochs", type=int, default=20)
    parser.add_argument("--timed-steps", type=int, default=200)
    args = parser.parse_args(argv)
    setup()
    family = make_family("halfcheetah")
    data = offline_data(family, torch.Generator().manual_seed(0))
    ways = {"K1": (1, False), "K7": (7, False), "branched": (1, True), "bc": (1, True, True)}
    planners = {name: planner_of(family, data, *way) for name, way in ways.items()}
    rate = best_rates(planners, args.transitions, args.blocks)
    per_epoch, per_step = fit_seconds(family, data, args.timed_epochs, args.timed_steps)
    alone = per_epoch * (args.epochs + args.refits * args.refit_epochs)
    with_members = alone + per_step * (args.member_steps + args.refits * args.refit_steps)
    rows = [
        comparison_row(
            "planning, K = 7 disagreement + cut-off (transitions/s)",
            rate["K7"],
            rate["K1"],
            "K = 1 with û",
            ratio=rate["K7"] / rate["K1"],
        ),
        comparison_row(
            "planning, branched h = 5 + real ratio 0.5 (transitions/s)",
            rate["branched"],
            rate["K1"],
            "full-horizon rollouts from the initial law",
            ratio=rate["branched"] / rate["K1"],
        ),
        comparison_row(
            "planning, the same + behaviour term bc_alpha = 2.5 (transitions/s)",
            rate["bc"],
            rate["branched"],
            "branched + real ratio 0.5 without it",
            ratio=rate["bc"] / rate["branched"],
        ),
        comparison_row(
            f"a run's model fits, VAE + members ({args.member_steps} + {args.refits} × "
            f"{args.refit_steps} steps) (s)",
            with_members,
            alone,
            "the VAE fit alone",
            ratio=with_members / alone,
        ),
    ]
    print_table(rows, ["figure", "ours", "baseline", "ratio", "baseline_is"])
    return rows


if __name__ == "__main__":
    main()
