"""Why a warm-started second planning phase destabilises: replay it and watch the critic.

Replays ``it2/planning`` of a ``recipes/joint_opt.py`` run from a snapshot of its checkpoint
taken after ``it2/penalty`` (model, penalty, κ̃ and the iteration-1 policy), in 1k-transition
chunks. After each chunk it reads the chunk's transitions from the replay buffer (storage
only, so the run's random stream is untouched: with the run's own phase seed the progress
values equal the run's log) and records the state range, the critic's min-Q on them, on
those with |angle| > 2π, and on a fixed reference set (the last 1k warm-up transitions).
The largest soft value any policy can reach in the simulation is printed beside them:
reward ≤ 0, the penalty bonus ≤ κ̃·max(−û) (û's last layer reads tanh units), and the entropy
bonus ≤ α·log(width of the action box) per step.

    python -m studies.critic_replay --task pendulum --seed 3 \
        --run-dir runs/joint/pendulum/seed3 --snapshot it2_snapshot.pt --out replay.json

Without the snapshot file the script makes it: it reruns the run's phases up to
``it2/penalty`` from the run's offline data (each phase is seeded from (seed, phase index),
so this is the run's own state; about an hour for the pendulum). ``--torch-seed`` replays
with another seed, ``--cold`` without the warm start (``joint.warm_start_policy=false``),
``--fresh-critic`` with the warm actor but freshly initialised critics;
``--override key=value`` (repeatable) must repeat any override the run was started with.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import tempfile
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDictBase

from iwvi.config.hydra import to_run_config
from iwvi.data import load_dataset
from iwvi.planning.sac import SACPlanner
from iwvi.tasks import make_family
from iwvi.trainers import (
    POLICY_OBS_KEYS,
    RunContext,
    Trainer,
    make_run_state,
    phase_seed,
    programs,
)
from iwvi.trainers.checkpoint import load_checkpoint
from iwvi.trainers.state import RunState

RECIPES = Path(__file__).resolve().parents[1] / "recipes"

PHASE = "it2/planning"
SNAPSHOT_AFTER = "it2/penalty"  # the phase before PHASE


class _ReachedPlanning(Exception):
    pass


def _stop_before_planning(state: RunState, phase) -> None:
    if phase.name == SNAPSHOT_AFTER:
        raise _ReachedPlanning


def make_trainer(args: argparse.Namespace, scratch: Path) -> Trainer:
    """The run's trainer at ``it2/planning``, from the snapshot (made first if missing)."""
    overrides = [f"task={args.task}", f"seed={args.seed}", f"run_dir={scratch}"]
    overrides += [
        "logger.backend=none",
        "progress=false",
        f"joint.warm_start_policy={not args.cold}",
        *args.override,
    ]
    with initialize_config_dir(config_dir=str(RECIPES / "config"), version_base="1.3"):
        config = to_run_config(compose("joint_opt", overrides=overrides))
    family = make_family(config.task, variant=config.variant)
    data, _ = load_dataset(Path(args.run_dir) / "offline_data", family)

    def build() -> Trainer:
        state = make_run_state(config, family, data)
        return Trainer(programs.joint(config), state, RunContext(config, family), scratch)

    trainer = build()
    index = trainer.phase_names.index(PHASE)
    snapshot = Path(args.snapshot)
    if not snapshot.exists():  # run the phases before it, as the run did, and keep that checkpoint
        trainer.register_op("on_checkpoint", _stop_before_planning)
        try:
            trainer.train()
        except _ReachedPlanning:
            shutil.copyfile(trainer.checkpoint_path, snapshot)
        trainer = build()
    trainer.load_state_dict(load_checkpoint(snapshot, map_location="cpu"))
    if trainer.state.completed != index:
        raise ValueError(
            f"snapshot {str(snapshot)!r} has {trainer.state.completed} phases done; expected {index} "
            f"(saved after it2/penalty)"
        )
    seed = phase_seed(config.seed, index) if args.torch_seed is None else args.torch_seed
    torch.manual_seed(seed)
    return trainer


def min_q(planner: SACPlanner, td: TensorDictBase) -> torch.Tensor:
    """min over the two critics of Q(s, a) on the transitions ``td`` ``[n]``."""
    loss = planner.loss_module
    values = []
    for params in loss.qvalue_network_params.unbind(0):
        with params.to_module(loss.qvalue_network), torch.no_grad():
            values.append(loss.qvalue_network(td.clone())["state_action_value"].squeeze(-1))
    return torch.stack(values).min(0).values


def value_bound(trainer: Trainer, planner: SACPlanner) -> float:
    """The largest soft value (as −``loss_actor`` reads it) any policy can reach."""
    last = trainer.state.penalty.net.body[-1]
    lowest_penalty = float(last.bias.detach().squeeze() - last.weight.detach().abs().sum())
    bonus = trainer.state.kappa * max(0.0, -lowest_penalty)
    family = trainer.context.family
    low, high = family.action_low, family.action_high
    entropy = planner.config.alpha * float(torch.log(high - low).sum())
    gamma = planner.gamma
    return (bonus + entropy) * gamma / (1 - gamma) + entropy


def replay(args: argparse.Namespace) -> dict:
    with tempfile.TemporaryDirectory() as scratch:  # the trainer's run_dir: nothing is written
        trainer = make_trainer(args, Path(scratch))
    state, context = trainer.state, trainer.context
    warm = context.config.joint.warm_start_policy and not args.fresh_critic
    init = state.policy_state if warm else None
    planner = context.planner(state, init, int(torch.randint(2**31 - 1, ())))  # as the run
    if args.fresh_critic:
        actor = {k: v for k, v in state.policy_state.items() if k.startswith("actor_network")}
        planner.warm_start({**planner.policy_state(), **actor}, mode="warm")
    storage, reference, rows = planner.replay_buffer.storage, None, []
    while planner.transitions < args.transitions:
        stats = planner.train(1000, progress=False)
        n = len(storage)
        chunk = storage[max(0, n - 1000) : n].reshape(-1)
        angle = chunk["observation"][:, context.family.angle_dims[0]].abs()
        q, spun = min_q(planner, chunk), angle > 2 * math.pi
        row = {
            k: round(float(stats[k]), 3) for k in ("episode_return", "loss_actor", "loss_qvalue")
        }
        row |= {
            "transitions": planner.transitions,
            "abs_angle_max": round(float(angle.max()), 2),
            "spun_fraction": round(float(spun.float().mean()), 3),
            "q_mean": round(float(q.mean()), 2),
            "q_max": round(float(q.max()), 2),
            "q_mean_spun": round(float(q[spun].mean()), 2) if spun.any() else None,
            "q_max_reference": round(float(min_q(planner, reference).max()), 2)
            if reference is not None
            else None,
        }
        if reference is None and planner.transitions >= planner.config.warmup_transitions:
            reference = chunk.select(*POLICY_OBS_KEYS, "action").clone()
        rows.append(row)
        print(json.dumps(row), flush=True)
    return {
        "task": args.task,
        "seed": args.seed,
        "torch_seed": args.torch_seed,
        "cold": args.cold,
        "fresh_critic": args.fresh_critic,
        "value_bound": round(value_bound(trainer, planner), 2),
        "rows": rows,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--run-dir", required=True, help="the joint run (its offline_data/)")
    parser.add_argument("--snapshot", required=True, help="checkpoint after it2/penalty")
    parser.add_argument("--transitions", type=int, default=30_000)
    parser.add_argument("--torch-seed", type=int, default=None, help="default: the run's")
    parser.add_argument("--cold", action="store_true", help="no warm start")
    parser.add_argument("--fresh-critic", action="store_true", help="warm actor, new critics")
    parser.add_argument("--out", required=True, help="JSON file (not overwritten)")
    parser.add_argument(
        "--override", action="append", default=[], help="Hydra override of the run's config"
    )
    args = parser.parse_args()
    if Path(args.out).exists():
        raise FileExistsError(f"--out {args.out!r} exists; choose another file")
    torch.set_num_threads(1)
    result = replay(args)
    Path(args.out).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
