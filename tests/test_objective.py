import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from iwvi.envs import LearnedBAMDP, SimulationBAMDPEnv
from iwvi.models import BAMDPModel
from iwvi.models.belief import GridBelief
from iwvi.planning import (
    ObjectiveEstimate,
    ObjectiveEstimator,
    SACConfig,
    SACPlanner,
    paired_difference,
    stratified_tasks,
)
from iwvi.tasks import TaskFamilyEnv, ViscousPendulum


class CountdownEnv(EnvBase):
    """Reward ``1`` per step; sub-env ``i`` terminates after ``i + 1`` steps."""

    def __init__(self, batch: int) -> None:
        super().__init__(batch_size=torch.Size([batch]))
        bs = self.batch_size
        self.observation_spec = Composite(observation=Unbounded(shape=(batch, 1)), shape=bs)
        self.action_spec = Bounded(-1.0, 1.0, shape=(batch, 1))
        self.reward_spec = Unbounded(shape=(batch, 1))
        flag = Categorical(2, shape=(batch, 1), dtype=torch.bool)
        self.full_done_spec = Composite(
            done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=bs
        )

    def _set_seed(self, seed):
        pass

    def _reset(self, tensordict=None, **kwargs):
        zeros = torch.zeros(self.batch_size[0], 1, dtype=torch.bool)
        return TensorDict(
            observation=torch.zeros(self.batch_size[0], 1),
            done=zeros,
            terminated=zeros.clone(),
            truncated=zeros.clone(),
            batch_size=self.batch_size,
        )

    def _step(self, tensordict):
        t = tensordict["observation"] + 1
        end = t >= torch.arange(1, self.batch_size[0] + 1).unsqueeze(-1)
        return TensorDict(
            observation=t,
            reward=torch.ones_like(t),
            done=end,
            terminated=end.clone(),
            truncated=torch.zeros_like(end),
            batch_size=self.batch_size,
        )


def constant_policy(value, key="observation"):
    return TensorDictModule(
        lambda obs: torch.full((*obs.shape[:-1], 1), float(value)),
        in_keys=[key],
        out_keys=["action"],
    )


def sim_env(batch, seed=0, tasks=None):
    torch.manual_seed(seed)
    family = ViscousPendulum()
    model = BAMDPModel(family.state_dim, family.action_dim)
    loc = torch.linspace(-1, 1, 5).unsqueeze(-1)
    log_var = torch.full((5, 1), -2.0)
    belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1), grid_size=16)
    bamdp = LearnedBAMDP(family, model, loc, log_var, belief)
    return SimulationBAMDPEnv(bamdp, batch_size=[batch], task_assignment=tasks)


def test_discounting_stops_at_each_episodes_first_done():
    gamma = 0.9
    est = ObjectiveEstimator(CountdownEnv(4), gamma=gamma, max_steps=10).estimate(
        constant_policy(0.0)
    )
    expected = torch.tensor([sum(gamma**t for t in range(k)) for k in range(1, 5)])
    torch.testing.assert_close(est.per_episode, expected)
    assert est.mean == pytest.approx(float(expected.mean()))
    assert est.stderr == pytest.approx(float(expected.std()) / 2)


def test_common_random_numbers_in_the_simulation():
    env = sim_env(32, tasks=stratified_tasks(32, 5))
    estimator = ObjectiveEstimator(env, gamma=0.99, seed=3, max_steps=50)
    a, a_again = estimator.estimate(constant_policy(1.0)), estimator.estimate(constant_policy(1.0))
    torch.testing.assert_close(a.per_episode, a_again.per_episode, rtol=0, atol=0)
    b = estimator.estimate(constant_policy(-1.0))
    diff = paired_difference(a, b)
    assert diff.mean == pytest.approx(a.mean - b.mean, abs=1e-4)
    assert diff.per_episode.abs().max() > 0
    other_seed = ObjectiveEstimator(env, gamma=0.99, seed=4, max_steps=50)
    assert not torch.equal(other_seed.estimate(constant_policy(1.0)).per_episode, a.per_episode)


def test_same_draws_under_two_models_of_one_latent_size():
    """Two models: the same tasks, latent noise and start states (only the model differs)."""
    tasks = stratified_tasks(16, 5)
    first, second = sim_env(16, seed=0, tasks=tasks), sim_env(16, seed=1, tasks=tasks)
    starts = []
    for env in (first, second):
        env.set_seed(7)
        starts.append(env.reset()["observation"])
    torch.testing.assert_close(*starts, rtol=0, atol=0)
    est = [ObjectiveEstimator(e, 0.99, seed=7, max_steps=20) for e in (first, second)]
    policy = constant_policy(0.5)
    assert not torch.equal(est[0].estimate(policy).per_episode, est[1].estimate(policy).per_episode)


def test_global_rng_untouched_and_stochastic_mode_repeatable():
    env = TaskFamilyEnv(ViscousPendulum(), [8])
    planner = SACPlanner(env, SACConfig(hidden=(8,), batch_size=4))
    stochastic = ObjectiveEstimator(
        TaskFamilyEnv(ViscousPendulum(), [8]), 0.99, seed=1, max_steps=20, deterministic=False
    )
    deterministic = ObjectiveEstimator(TaskFamilyEnv(ViscousPendulum(), [8]), 0.99, seed=1)
    state = torch.get_rng_state()
    a, b = stochastic.estimate(planner.policy), stochastic.estimate(planner.policy)
    c = deterministic.estimate(planner.policy)
    assert torch.equal(torch.get_rng_state(), state)
    torch.testing.assert_close(a.per_episode, b.per_episode, rtol=0, atol=0)
    assert math.isfinite(c.mean) and c.per_episode.shape == (8,)


def test_bad_arguments():
    with pytest.raises(ValueError, match="N >= 2"):
        ObjectiveEstimator(TaskFamilyEnv(ViscousPendulum(), [1]), 0.99)
    with pytest.raises(ValueError, match="gamma="):
        ObjectiveEstimator(CountdownEnv(2), 1.5, max_steps=3)
    with pytest.raises(ValueError, match="max_steps"):
        ObjectiveEstimator(CountdownEnv(2), 0.9)
    with pytest.raises(ValueError, match="num_episodes"):
        stratified_tasks(0, 3)
    a = ObjectiveEstimate(0.0, 0.0, torch.zeros(3))
    with pytest.raises(ValueError, match="same episodes"):
        paired_difference(a, ObjectiveEstimate(0.0, 0.0, torch.zeros(4)))
