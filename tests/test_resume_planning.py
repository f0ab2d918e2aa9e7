"""A planning phase checkpoints while it runs, and a killed run resumes inside it."""

import dataclasses

import pytest
import torch

from conftest import TINY_ORACLE_SAC, assert_same_results, make_trainer, tiny_config
from iwvi.config import SimConfig
from iwvi.planning import ObjectiveEstimator, SACPlanner
from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
from iwvi.trainers.checkpoint import load_checkpoint, save_checkpoint

SAC = dataclasses.replace(TINY_ORACLE_SAC, check_every=16)


class Interrupted(Exception):
    """Stands for a kill right after a checkpoint was written."""


def make_planner(seed: int = 3) -> SACPlanner:
    family = ViscousPendulum()
    env = TaskFamilyEnv(family, batch_size=[SAC.num_envs])
    objective = ObjectiveEstimator(TaskFamilyEnv(family, batch_size=[4]), gamma=0.99, seed=1)
    return SACPlanner(env, SAC, objective=objective, seed=seed)


def test_planner_resumes_an_interrupted_call_from_its_checkpoint(tmp_path):
    saved = []  # each state through a real (weights_only) checkpoint file, when it is taken
    path = tmp_path / "progress.pt"

    def checkpoint(state):
        save_checkpoint({"planner": state}, path)
        saved.append(load_checkpoint(path)["planner"])

    reference = make_planner()
    full = reference.train(progress=False, checkpoint=checkpoint, checkpoint_every=32)
    assert [s["planner"]["transitions"] for s in saved] == [32, 64]

    resumed = make_planner()
    resumed.load_phase_state(saved[0])
    assert resumed.transitions == 32 and len(resumed.replay_buffer) == 32
    stats = resumed.train(progress=False)

    assert stats["transitions"] == full["transitions"] == SAC.total_transitions
    # the envs, running episodes and random streams were carried: the call ends as the
    # uninterrupted one did, bit for bit (its checks, losses, returns and networks)
    assert resumed.checks == reference.checks and resumed.kept_check == reference.kept_check
    for key in full.keys() - {"seconds"}:
        assert stats[key] == full[key] or (stats[key] != stats[key] and full[key] != full[key]), key
    mine, theirs = resumed.policy_state(), reference.policy_state()
    assert all(torch.equal(mine[k], theirs[k]) for k in theirs)


def test_negative_checkpoint_interval_is_a_named_error():
    with pytest.raises(ValueError, match="checkpoint_every"):
        dataclasses.replace(tiny_config(), checkpoint_every=-1)


def branched(config):
    """Rollouts branched from the data, with real transitions in SAC's batch."""
    sac = dataclasses.replace(config.sac, real_ratio=0.5)
    return dataclasses.replace(config, sim=SimConfig(start="offline", rollout_length=5), sac=sac)


def ensemble_cutoff(config):
    """The same with an ensemble of three, its disagreement as the penalty and a cut-off."""
    config = branched(config)
    model = dataclasses.replace(config.model, ensemble=3, ensemble_steps=50)
    penalty = dataclasses.replace(config.penalty, signal="disagreement", cutoff_quantile=0.9)
    return dataclasses.replace(config, model=model, penalty=penalty)


ROLLOUTS = {"initial_law": lambda config: config, "branched": branched, "ensemble": ensemble_cutoff}


@pytest.mark.slow
@pytest.mark.parametrize("rollouts", ROLLOUTS)
def test_a_run_killed_inside_planning_resumes_there(rollouts, tmp_path):
    config = ROLLOUTS[rollouts](tiny_config(outer=1))
    config = dataclasses.replace(
        config,
        checkpoint_every=40,
        sac=dataclasses.replace(config.sac, total_transitions=160, check_every=40),
    )
    uninterrupted = make_trainer(config, tmp_path / "a").train()

    trainer = make_trainer(config, tmp_path / "b")
    writes = []

    def save_then_die() -> None:
        trainer.save()
        writes.append(trainer.state.phase_progress["planner"]["planner"]["transitions"])
        if len(writes) == 2:
            raise Interrupted

    trainer.context.checkpoint = save_then_die
    with pytest.raises(Interrupted):
        trainer.train()
    written = load_checkpoint(tmp_path / "b" / "checkpoint.pt")
    assert written["phase_names"][written["completed"]] == "it1/planning"
    assert written["phase_progress"]["phase"] == "it1/planning"

    results = make_trainer(config, tmp_path / "b").train()
    assert results["phases"]["it1/planning"].pop("resumed_at") == [writes[-1]] == [80]
    assert load_checkpoint(tmp_path / "b" / "checkpoint.pt")["phase_progress"] is None
    # the resumed run ends bit-identical to the uninterrupted one: every check, loss, return
    assert_same_results(results, uninterrupted)
