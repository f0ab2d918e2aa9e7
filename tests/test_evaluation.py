import pytest
import torch
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import RandomPolicy, check_env_specs

from conftest import TINY_ORACLE_SAC
from iwvi.data import collect_offline_dataset
from iwvi.envs import BeliefTransform
from iwvi.evaluation import discounted_returns, evaluate_in_real_bamdp, make_evaluation_env
from iwvi.evaluation.controllers import PendulumSwingUp, pendulum_swing_up_policy
from iwvi.models import BAMDPModel
from iwvi.models.belief import GridBelief
from iwvi.tasks import ViscousPendulum


def test_discounted_returns():
    reward = torch.tensor([[1.0, 1.0, 1.0], [0.0, 0.0, 2.0]]).unsqueeze(-1)
    torch.testing.assert_close(discounted_returns(reward, 0.5), torch.tensor([1.75, 0.5]))


def test_same_seed_same_numbers_and_paired_tasks():
    family = ViscousPendulum()
    policy = pendulum_swing_up_policy()
    a = evaluate_in_real_bamdp(family, policy, num_tasks=20, seed=3)
    b = evaluate_in_real_bamdp(family, policy, num_tasks=20, seed=3)
    assert torch.equal(a.per_task, b.per_task)
    random = RandomPolicy(make_evaluation_env(family, 20).action_spec)
    r1 = evaluate_in_real_bamdp(family, random, num_tasks=20, seed=3)
    r2 = evaluate_in_real_bamdp(family, random, num_tasks=20, seed=3)
    assert torch.equal(r1.per_task, r2.per_task)
    assert torch.equal(r1.task_params, a.task_params)  # paired: the same tasks for both
    other = evaluate_in_real_bamdp(family, policy, num_tasks=20, seed=4)
    assert not torch.equal(other.task_params, a.task_params)


def test_a_swing_up_controller_beats_random_and_the_bounds_make_sense():
    family = ViscousPendulum()
    env = make_evaluation_env(family, 100)
    random = evaluate_in_real_bamdp(family, RandomPolicy(env.action_spec), num_tasks=100)
    controller = evaluate_in_real_bamdp(family, pendulum_swing_up_policy(), num_tasks=100)
    assert controller.mean > random.mean + 30
    ceiling = 0.0
    floor = -(1 - 0.99**200) / (1 - 0.99)  # reward −1 at every step
    assert floor <= random.mean < controller.mean <= ceiling
    # a policy that never swings up scores about −86.6 (the paper's Sect. V-B)
    assert -88 < random.mean < -78


def test_evaluation_with_online_belief():
    family = ViscousPendulum()
    data = collect_offline_dataset(family, num_tasks=4, num_transitions=20)
    model = BAMDPModel(2, 1)
    belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1), grid_size=16)
    result = evaluate_in_real_bamdp(
        family, pendulum_swing_up_policy(), belief, num_tasks=5, keep_rollout=True
    )
    traj = result.rollout
    assert traj["belief", "loc"].shape == (5, 200, 1)
    assert not torch.equal(traj["next", "belief", "loc"][:, -1], traj["belief", "loc"][:, 0])
    env = make_evaluation_env(family, 3, belief=belief)
    assert isinstance(env.transform, BeliefTransform)
    check_env_specs(env)
    assert data.batch_size == (4, 20)


class TrueViscositySwingUp(torch.nn.Module):
    """An oracle controller: the swing-up law compensating each task's true viscosity."""

    def forward(self, state, params):
        base = PendulumSwingUp(viscosity=0.0)(state)
        torque = base.squeeze(-1) + params[..., 0] * state[..., 1]
        return torque.clamp(-2.0, 2.0).unsqueeze(-1)


def test_an_oracle_with_the_true_parameters_beats_random():
    family = ViscousPendulum()
    oracle = TensorDictModule(
        TrueViscositySwingUp(), in_keys=["observation", "task_params"], out_keys=["action"]
    )
    random = RandomPolicy(make_evaluation_env(family, 100).action_spec)
    o = evaluate_in_real_bamdp(family, oracle, num_tasks=100)
    r = evaluate_in_real_bamdp(family, random, num_tasks=100)
    blind = evaluate_in_real_bamdp(family, pendulum_swing_up_policy(), num_tasks=100)
    assert o.mean > r.mean + 30
    assert o.mean >= blind.mean - 1.0  # knowing c does not hurt


def test_the_oracle_keeps_its_best_checked_iterate_by_its_own_objective():
    from iwvi.evaluation.bounds import evaluate_bounds, oracle_objective
    from iwvi.tasks import ViscousPendulum

    family = ViscousPendulum()
    sac = TINY_ORACLE_SAC
    objective = oracle_objective(family, episodes=4, gamma=0.99, seed=5)
    kwargs = {"num_tasks": 3, "seed": 0}
    torch.manual_seed(0)
    out = evaluate_bounds(family, kwargs, random=False, oracle_sac=sac, objective=objective)
    checks = out["oracle"]["checks"]
    assert [c["transitions"] for c in checks] == [32, 64, 96]
    best = max(checks, key=lambda c: c["mean"])
    assert out["oracle"]["kept_transitions"] == best["transitions"]
    assert out["oracle"]["trained_transitions"] == 96  # no patience: the whole budget
    # without an objective: the last iterate, no checks recorded
    torch.manual_seed(0)
    plain = evaluate_bounds(family, kwargs, random=False, oracle_sac=sac)
    assert "checks" not in plain["oracle"] and len(plain["oracle"]["per_task"]) == 3


def test_an_interrupted_oracle_resumes_from_its_last_checkpoint():
    from iwvi.evaluation.bounds import oracle_objective, train_oracle
    from iwvi.tasks import ViscousPendulum

    family = ViscousPendulum()
    sac = TINY_ORACLE_SAC
    saved = []

    def save_then_stop(progress):
        saved.append(progress)
        raise KeyboardInterrupt  # stands for a kill right after the write

    objective = oracle_objective(family, episodes=4, gamma=0.99, seed=5)
    with pytest.raises(KeyboardInterrupt):
        train_oracle(
            family, sac, False, objective=objective, checkpoint=save_then_stop, checkpoint_every=48
        )
    resumed = train_oracle(family, sac, False, objective=objective, resume=saved[0])
    assert saved[0]["planner"]["transitions"] == 48
    assert resumed.transitions == 96 and [c.transitions for c in resumed.checks] == [32, 64, 96]
