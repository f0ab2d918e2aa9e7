"""Collection cost: the planner's hand loop vs TorchRL's ``Collector``, as a share of planning.

On the pendulum simulation BAMDP with the trainer's shapes (B = 8 envs, the default grid
belief, 256×256 networks, the policy reading (s, μ_b, log σ²_b)), one env step of
collection is timed four ways, each ending with the step's transitions in a replay buffer
and the returns of the episodes it finished summed:

- ``hand loop``: policy (or nothing else), ``env.step_and_maybe_reset``, ``select`` +
  ``extend``, returns tracked by hand (what :class:`~iwvi.planning.SACPlanner` does);
- ``Collector``: ``torchrl.collectors.Collector`` (0.15's name for ``SyncDataCollector``)
  with ``frames_per_batch = B`` (one env step per batch), default options, same bookkeeping;
- ``Collector + RewardSum``: the env wrapped in ``RewardSum``, returns read from
  ``("next", "episode_reward")`` at ``done``;
- ``... track_traj_ids=False``: the same without the collector's trajectory ids (whose
  update tests ``done.any()`` every step: a host sync on an accelerator).

``StepCounter`` is not used: the simulation env counts steps and truncates at the horizon
itself. A planning iteration is one env step of the hand loop plus its ``B × utd_ratio``
fused SAC updates (:meth:`SACPlanner.update`, the default path), and each collector's extra
time per env step over the hand loop is stated as a share of it. :meth:`SACPlanner.train`
per env step (collection, now by the collector, updates and bookkeeping) is printed beside
it. Blocks are interleaved across variants and the best block (thread time) is kept.

    python -m benchmarks.bench_collector [--rounds 5 --steps 40 --iterations 8]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase, RewardSum, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from benchmarks.bench_objective import OBS_KEYS, sim_env
from benchmarks.common import peak_rss_mb, print_table, setup
from iwvi.models import BAMDPModel
from iwvi.planning import SACConfig, SACPlanner

NUM_ENVS = 8
KEYS = [
    *OBS_KEYS,
    "action",
    *[("next", key) for key in OBS_KEYS],
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
]
HAND = "hand loop"


def _buffer() -> TensorDictReplayBuffer:
    return TensorDictReplayBuffer(storage=LazyTensorStorage(100_000))


class _HandReturns:
    """The planner's episode bookkeeping: a running return per env, summed at ``done``."""

    def __init__(self) -> None:
        self.running = torch.zeros(NUM_ENVS)

    def __call__(self, td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        self.running += td.get(("next", "reward")).reshape(-1)
        done = td.get(("next", "done")).reshape(-1)
        out = (self.running * done).sum(), done.sum()
        self.running.masked_fill_(done, 0.0)
        return out


def _reward_sum_returns(td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
    done = td.get(("next", "done")).reshape(-1)
    return (td.get(("next", "episode_reward")).reshape(-1) * done).sum(), done.sum()


def hand_step(env: EnvBase, policy) -> Callable[[], None]:
    """One env step as the planner's hand loop takes it."""
    buffer, returns = _buffer(), _HandReturns()
    carrier = [env.reset()]

    @torch.no_grad()
    def step() -> None:
        with set_exploration_type(ExplorationType.RANDOM):
            td = policy(carrier[0])
        td, carrier[0] = env.step_and_maybe_reset(td)
        transitions = td.select(*KEYS)
        buffer.extend(transitions)
        returns(transitions)

    return step


def collector_step(env: EnvBase, policy, reward_sum: bool, **options) -> Callable[[], None]:
    """One batch (one env step) of a ``Collector`` yielding ``[B, 1]`` batches."""
    if reward_sum:
        env = TransformedEnv(env, RewardSum())
    collector = Collector(
        env,
        policy,
        frames_per_batch=NUM_ENVS,
        total_frames=-1,
        init_random_frames=0,
        exploration_type=ExplorationType.RANDOM,
        auto_register_policy_transforms=False,
        **options,
    )
    batches = iter(collector)
    buffer = _buffer()
    returns = _reward_sum_returns if reward_sum else _HandReturns()

    def step() -> None:
        data = next(batches).reshape(-1)
        buffer.extend(data.select(*KEYS))
        returns(data)

    return step


def main(argv: list[str] | None = None) -> dict[str, float]:
    """Runs the benchmark, prints the table and returns the measured figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=40, help="env steps per collection block")
    parser.add_argument("--iterations", type=int, default=8, help="env steps per SAC block")
    args = parser.parse_args(argv)
    setup()
    torch.manual_seed(0)
    model = BAMDPModel(2, 1)
    warmup = 512
    cfg = SACConfig(num_envs=NUM_ENVS, warmup_transitions=warmup, total_transitions=warmup)
    planner = SACPlanner(sim_env(model, NUM_ENVS), cfg, obs_keys=OBS_KEYS)
    planner.train(warmup, progress=False)  # fills the replay buffer; the updates start next
    policy = planner.policy
    steps = {
        HAND: hand_step(sim_env(model, NUM_ENVS), policy),
        "Collector": collector_step(sim_env(model, NUM_ENVS), policy, False),
        "Collector + RewardSum": collector_step(sim_env(model, NUM_ENVS), policy, True),
        "Collector + RewardSum, track_traj_ids=False": collector_step(
            sim_env(model, NUM_ENVS), policy, True, track_traj_ids=False
        ),
    }
    for step in steps.values():  # warm-up calls
        for _ in range(3):
            step()
    best = dict.fromkeys(steps, float("inf"))
    updates = train = float("inf")
    for _ in range(args.rounds):
        for name, step in steps.items():
            start = time.thread_time()
            for _ in range(args.steps):
                step()
            best[name] = min(best[name], (time.thread_time() - start) / args.steps)
        start = time.thread_time()
        for _ in range(args.iterations):
            planner.update(NUM_ENVS * cfg.utd_ratio)
        updates = min(updates, (time.thread_time() - start) / args.iterations)
        start = time.thread_time()
        planner.train(NUM_ENVS * args.iterations, progress=False)
        train = min(train, (time.thread_time() - start) / args.iterations)
    hand = best[HAND]
    iteration = hand + updates
    out: dict[str, float] = {
        "iteration_ms": 1e3 * iteration,
        "updates_ms": 1e3 * updates,
        "train_ms_per_step": 1e3 * train,
    }
    rows = []
    for name, seconds in best.items():
        share = (seconds - hand) / iteration
        out[f"{name} ms"] = 1e3 * seconds
        out[f"{name} share"] = share
        rows.append(
            {
                "collection": name,
                "ms/env step": 1e3 * seconds,
                "vs hand": seconds / hand,
                "extra ms": 1e3 * (seconds - hand),
                "extra / planning iteration": f"{share:.2%}",
            }
        )
    print(
        f"\ncollection on the simulation BAMDP, B = {NUM_ENVS}, 256x256 policy, one thread; "
        f"planning iteration = hand-loop step + {NUM_ENVS} fused SAC updates "
        f"({1e3 * updates:.1f} ms) = {1e3 * iteration:.1f} ms"
    )
    print_table(rows, list(rows[0]))
    print(f"SACPlanner.train (collector) per env step: {1e3 * train:.1f} ms")
    return out


def table_rows(result: dict[str, float]) -> list[dict]:
    """One row per collector variant: its extra time per env step vs a planning iteration."""
    return [
        {
            "figure": f"{name}: extra collection time, share of a SAC planning iteration",
            "ours": result[f"{name} ms"] - result[f"{HAND} ms"],
            "baseline": result["iteration_ms"],
            "baseline_is": "one planning iteration (B=8 transitions + 8 fused updates), ms",
            "ratio": result[f"{name} share"],
            "peak_rss_mb": peak_rss_mb(),
        }
        for name in (
            "Collector",
            "Collector + RewardSum",
            "Collector + RewardSum, track_traj_ids=False",
        )
    ]


if __name__ == "__main__":
    main()
