"""Rollouts branched from the offline data, and real transitions in SAC's batch."""

import dataclasses

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs.utils import check_env_specs

from conftest import make_trainer, tiny_config
from iwvi.config import SACConfig, SimConfig
from iwvi.data import collect_offline_dataset
from iwvi.envs import (
    LearnedBAMDP,
    SimulationBAMDPEnv,
    offline_starts,
    offline_transitions,
    prefix_beliefs,
)
from iwvi.models import BAMDPModel
from iwvi.models.belief import GridBelief
from iwvi.planning import SACPlanner
from iwvi.planning.update import draw_batches
from iwvi.tasks import ViscousPendulum


@pytest.fixture(scope="module")
def offline():
    torch.manual_seed(0)
    family = ViscousPendulum()
    data = collect_offline_dataset(family, num_tasks=5, num_transitions=40, seed=3)
    model = BAMDPModel(2, 1)
    belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1), grid_size=16)
    loc, log_var = model.encode(data)
    bamdp = LearnedBAMDP(family, model, loc.detach(), log_var.detach(), belief)
    return family, data, belief, bamdp


def test_a_branched_start_carries_the_belief_of_its_offline_prefix(offline):
    _, data, belief, bamdp = offline
    starts = offline_starts(belief, data)
    env = SimulationBAMDPEnv(bamdp, batch_size=[64], starts=starts, rollout_length=3)
    env.set_seed(0)
    check_env_specs(env)
    td = env.reset()
    num_steps = data.batch_size[1]
    for i in range(64):
        # the start the env drew: the offline state it reset to, in the task it came from
        rows = (data["observation"] == td["observation"][i]).all(-1).nonzero()
        assert len(rows) >= 1
        task, t = rows[0].tolist()
        assert td["task_index"][i] == task
        # the online updater run by hand over that episode's first t transitions
        state = belief.init_state([1])
        for k in range(t):
            step = data[task, k]
            state = belief.update(
                state,
                step["observation"][None],
                step["action"][None],
                step["next", "observation"][None],
            )
        for key in state.keys():  # one task alone rounds unlike five in one batch
            torch.testing.assert_close(td["belief", key][i], state[key][0], rtol=1e-3, atol=1e-3)
    assert len(starts) == data.batch_size[0] * num_steps


def test_branched_rollouts_truncate_after_their_length(offline):
    _, data, belief, bamdp = offline
    env = SimulationBAMDPEnv(
        bamdp, batch_size=[8], starts=offline_starts(belief, data), rollout_length=4
    )
    env.set_seed(1)
    rollout = env.rollout(12, break_when_any_done=False)
    truncated = rollout["next", "truncated"].squeeze(-1)
    assert truncated[:, 3].all() and truncated[:, 7].all() and not truncated[:, :3].any()
    with pytest.raises(ValueError, match="exclude each other"):
        SimulationBAMDPEnv(
            bamdp, [2], starts=offline_starts(belief, data), task_assignment=torch.zeros(2)
        )


def test_real_transitions_carry_the_known_reward_and_the_prefix_beliefs(offline):
    family, data, belief, _ = offline
    beliefs = prefix_beliefs(belief, data)
    real = offline_transitions(family, data, beliefs)
    expected = family.transition_reward(
        data["observation"], data["action"], data["next", "observation"]
    )
    torch.testing.assert_close(real["next", "reward"].squeeze(-1), expected.reshape(-1))
    torch.testing.assert_close(real["belief", "loc"], beliefs["belief", "loc"].reshape(-1, 1))
    assert not real["next", "terminated"].any()


@pytest.mark.parametrize("ratio", [0.25, 0.5])
def test_the_real_ratio_batch_holds_the_stated_fraction(ratio):
    replay = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    replay.extend(TensorDict(x=-torch.ones(100, 1), batch_size=[100]))
    real = TensorDict(x=torch.ones(30, 1), batch_size=[30])
    config = SACConfig(batch_size=32, real_ratio=ratio)
    batch = draw_batches(replay, 5, config.batch_size, real, config.real_batch)
    assert batch.batch_size == torch.Size([5, 32])
    real_per_step = (batch["x"] > 0).sum((1, 2))
    assert (real_per_step == round(ratio * 32)).all()


def test_a_real_ratio_without_real_transitions_is_a_named_error(offline):
    bamdp = offline[-1]
    env = SimulationBAMDPEnv(bamdp, batch_size=[2])
    with pytest.raises(ValueError, match=r"real_ratio=0\.5 needs real_transitions"):
        SACPlanner(env, SACConfig(hidden=(8,), real_ratio=0.5), obs_keys=["observation"])
    with pytest.raises(ValueError, match="real_ratio"):
        SACConfig(batch_size=4, real_ratio=0.9)  # no simulated transition left


def test_a_branched_run_with_real_batches_trains_and_is_repeatable(tmp_path):
    config = tiny_config(outer=1)
    config = dataclasses.replace(
        config,
        sim=SimConfig(start="offline", rollout_length=5),
        sac=dataclasses.replace(config.sac, real_ratio=0.5),
    )

    def policy(run_config, name):
        trainer = make_trainer(run_config, tmp_path / name)
        trainer.train()
        return trainer.state.policy_state["policy"]

    a, b = policy(config, "a"), policy(config, "b")
    assert all(torch.equal(a[k], b[k]) for k in a)
    plain = policy(tiny_config(outer=1), "c")
    assert not all(torch.equal(a[k], plain[k]) for k in a)
