import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from torchrl.envs.utils import check_env_specs

from iwvi.tasks import (
    GYM_IDS,
    CartpoleSwingUp,
    TaskFamilyEnv,
    ViscousPendulum,
    make_family,
)


def pendulum_reference(state, action, c):
    """Per-sample the paper's appendix, experiment settings pendulum in plain Python floats."""
    theta, theta_dot = float(state[0]), float(state[1])
    u = min(max(float(action[0]), -2.0), 2.0)
    g, l, m, dt = 10.0, 1.0, 0.5, 0.1
    acc = -(3 * g / (2 * l)) * math.sin(theta + math.pi) + 3.0 / (m * l**2) * (-c * theta_dot + u)
    theta_dot_new = theta_dot + acc * dt
    theta_new = theta + theta_dot_new * dt
    theta_dot_new = min(max(theta_dot_new, -20.0), 20.0)
    return np.array([theta_new, theta_dot_new])


def cartpole_reference(state, action, pole_mass, half_length):
    """Per-sample gym cart-pole equations with semi-implicit Euler, in numpy float64."""
    x, x_dot, theta, theta_dot = (float(v) for v in state)
    force = float(np.clip(action[0], -10.0, 10.0))
    g, tau, total = 9.8, 0.05, 1.0 + pole_mass
    polemass_length = pole_mass * half_length
    temp = (force + polemass_length * theta_dot**2 * np.sin(theta)) / total
    theta_acc = (g * np.sin(theta) - np.cos(theta) * temp) / (
        half_length * (4.0 / 3.0 - pole_mass * np.cos(theta) ** 2 / total)
    )
    x_acc = temp - polemass_length * theta_acc * np.cos(theta) / total
    x_dot = x_dot + tau * x_acc
    x = x + tau * x_dot
    theta_dot = theta_dot + tau * theta_acc
    theta = theta + tau * theta_dot
    return np.array([x, x_dot, theta, theta_dot])


def test_pendulum_matches_per_sample_reference():
    family = ViscousPendulum()
    g = torch.Generator().manual_seed(0)
    state = family.sample_initial_state((512,), g) * torch.tensor([3.0, 3.0])
    action = 6 * torch.rand(512, 1, generator=g) - 3  # some outside [-2, 2]: clipped
    params = family.sample_params((512,), g)
    batched = family.step(state.double(), action.double(), params.double()).numpy()
    for i in range(512):
        ref = pendulum_reference(state[i].double(), action[i].double(), float(params[i, 0]))
        np.testing.assert_allclose(batched[i], ref, atol=1e-5, rtol=0)
    # float32 path agrees too
    np.testing.assert_allclose(family.step(state, action, params).numpy(), batched, atol=1e-4)


def test_cartpole_matches_per_sample_reference():
    family = CartpoleSwingUp()
    g = torch.Generator().manual_seed(1)
    state = family.sample_initial_state((512,), g) * 4
    action = 30 * torch.rand(512, 1, generator=g) - 15
    params = family.sample_params((512,), g)
    batched = family.step(state.double(), action.double(), params.double()).numpy()
    for i in range(512):
        ref = cartpole_reference(state[i].double().numpy(), action[i].numpy(), *params[i].tolist())
        np.testing.assert_allclose(batched[i], ref, atol=1e-5, rtol=0)


def _pendulum_energy(state):
    # θ̈ = (3g/2l) sin θ at c = 0, u = 0 conserves ½θ̇² + (3g/2l) cos θ.
    return 0.5 * state[..., 1] ** 2 + 15.0 * torch.cos(state[..., 0])


def test_pendulum_energy_drift_is_bounded_by_semi_implicit_euler():
    family = ViscousPendulum()
    state = torch.tensor([[math.pi - 0.5, 0.0]], dtype=torch.float64)
    zero = torch.zeros(1, 1, dtype=torch.float64)
    c = torch.zeros(1, 1, dtype=torch.float64)
    energies, explicit = [], state.clone()
    e0 = _pendulum_energy(state)
    for _ in range(4000):
        state = family.step(state, zero, c)
        energies.append(_pendulum_energy(state))
        # explicit Euler for contrast: its energy grows without bound
        th, thd = explicit[..., 0], explicit[..., 1]
        explicit = torch.stack((th + 0.1 * thd, thd + 0.1 * 15.0 * torch.sin(th)), -1)
    deviation = (torch.cat(energies) - e0).abs()
    # Symplectic: the error oscillates with amplitude O(dt) and does not grow.
    assert deviation.max() < 0.1 * 15.0
    assert deviation[2000:].max() <= 1.05 * deviation[:2000].max()
    assert (_pendulum_energy(explicit) - e0).abs().item() > 10 * deviation.max()


@pytest.mark.parametrize(
    "family", [ViscousPendulum(), CartpoleSwingUp(), make_family("cartpole", variant="ref")]
)
def test_parameters_and_initial_states_in_their_ranges(family):
    g = torch.Generator().manual_seed(0)
    params = family.sample_params((10_000,), g)
    assert family.params.contains(params).all()
    spread = params.max(0).values - params.min(0).values
    assert (spread > 0.95 * (family.params.high - family.params.low)).all()
    s0 = family.sample_initial_state((10_000,), g)
    assert s0.shape == (10_000, family.state_dim) and torch.isfinite(s0).all()


def test_initial_laws_follow_spec():
    g = torch.Generator().manual_seed(0)
    s = ViscousPendulum().sample_initial_state((20_000,), g)
    assert s[:, 0].min() >= 0.25 * math.pi and s[:, 0].max() <= 1.75 * math.pi
    assert s[:, 1].abs().max() <= 5.0 and s[:, 1].abs().max() > 4.9
    c = CartpoleSwingUp().sample_initial_state((20_000,), g)
    assert c[:, 2].abs().max() <= math.pi and c[:, 2].abs().max() > 3.1
    assert c[:, [0, 1, 3]].abs().max() <= 0.5
    ref = make_family("cartpole", variant="ref").sample_initial_state((20_000,), g)
    assert ref[:, 2].min() >= 0 and ref[:, 2].max() < 2 * math.pi
    assert abs(ref[:, 0].std().item() - 0.5) < 0.02


def test_reward_is_upright_bonus_on_pre_step_state():
    family = ViscousPendulum()
    s = torch.tensor([[0.0, 0.0], [math.pi, 0.0], [2 * math.pi, 0.0]])
    r = family.reward(s, torch.zeros(3, 1))
    torch.testing.assert_close(r, -(1 - torch.exp(-0.5 * s[:, 0] ** 2)))
    assert r[0] == 0 and r[2] < -0.99  # not wrapped


@pytest.mark.parametrize("family", [ViscousPendulum(), CartpoleSwingUp()])
@pytest.mark.parametrize("batch_size", [(), (8,)])
def test_torchrl_env_specs(family, batch_size):
    env = TaskFamilyEnv(family, batch_size=batch_size)
    env.set_seed(0)
    check_env_specs(env)


def test_torchrl_env_truncates_at_horizon_and_redraws_tasks():
    env = TaskFamilyEnv(ViscousPendulum(), batch_size=[4])
    env.set_seed(0)
    rollout = env.rollout(450, break_when_any_done=False)
    done = rollout["next", "done"].squeeze(-1)
    assert done[:, 199].all() and done[:, 399].all() and done.sum() == 8
    assert not rollout["next", "terminated"].any()
    params = rollout["task_params"]
    assert (params[:, :200] == params[:, :1]).all()  # fixed within an episode
    assert (params[:, 200] != params[:, 0]).all()  # redrawn at reset
    # reward is computed on the pre-step state
    expected = ViscousPendulum().reward(rollout["observation"], rollout["action"])
    torch.testing.assert_close(rollout["next", "reward"].squeeze(-1), expected)


def test_torchrl_env_seeding_is_repeatable():
    def run(seed):
        env = TaskFamilyEnv(CartpoleSwingUp(), batch_size=[3])
        env.set_seed(seed)
        torch.manual_seed(seed)
        return env.rollout(20)

    a, b, c = run(0), run(0), run(1)
    assert (a == b).all()
    assert not torch.equal(a["observation"], c["observation"])


def test_fixed_params_are_validated():
    with pytest.raises(ValueError, match="params has shape"):
        TaskFamilyEnv(ViscousPendulum(), batch_size=[4], params=torch.zeros(3, 1))


UPRIGHT_IDS = sorted(i for i, name in GYM_IDS.items() if name in ("pendulum", "cartpole"))


@pytest.mark.parametrize("env_id", UPRIGHT_IDS)  # HalfCheetah: tests/test_mujoco.py
def test_gymnasium_env_checker(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32
    family = env.unwrapped.family
    assert family.params.contains(torch.as_tensor(info["task_params"])).item()
    steps = 0
    truncated = False
    while not truncated:
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        assert not terminated and reward <= 0
        steps += 1
    assert steps == family.horizon


def test_gymnasium_env_matches_batched_dynamics():
    env = gym.make("iwvi/ViscousPendulum-v0").unwrapped
    obs, info = env.reset(seed=0)
    action = np.array([1.5], dtype=np.float32)
    nxt, *_ = env.step(action)
    expected = pendulum_reference(obs, action, float(info["task_params"][0]))
    np.testing.assert_allclose(nxt, expected, atol=1e-5)


def test_unknown_family_and_variant_are_rejected():
    with pytest.raises(ValueError, match="task='acrobot'"):
        make_family("acrobot")
    with pytest.raises(ValueError, match="variant='foo'"):
        make_family("pendulum", variant="foo")
    with pytest.raises(ValueError, match="expected low <= high"):
        ViscousPendulum(viscosity_range=(0.3, 0.0))
