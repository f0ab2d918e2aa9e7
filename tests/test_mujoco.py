"""MuJoCo models as task families: equal to gymnasium's step at unit scales, per-task scales
that change the physics, TorchRL and gymnasium checks, and the main job on HalfCheetah."""

import json
import os
import signal
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from torchrl.envs.utils import check_env_specs

from conftest import REPO, assert_same_results, kill_env, page_command, page_files

pytest.importorskip("mujoco")

import fault_injection
from iwvi.tasks import TaskFamilyEnv, make_family
from iwvi.tasks.laws import LogUniform
from iwvi.tasks.mujoco import FieldScale, HalfCheetahMassDamping, MujocoFamily
from iwvi.trainers.checkpoint import load_checkpoint


@pytest.fixture(scope="module")
def cheetah():
    return HalfCheetahMassDamping()


def gym_state(env) -> np.ndarray:
    data = env.unwrapped.data
    return np.concatenate((data.qpos[1:], data.qvel))


def test_unit_scales_step_exactly_as_gymnasium_for_8_tasks_at_once(cheetah):
    envs = [gym.make("HalfCheetah-v5") for _ in range(8)]
    for seed, env in enumerate(envs):
        env.reset(seed=seed)
    rng = np.random.default_rng(0)
    ones = torch.ones(8, 2, dtype=torch.float64)
    worst = 0.0
    for _ in range(50):
        state = torch.as_tensor(np.stack([gym_state(env) for env in envs]))
        action = rng.uniform(-1, 1, (8, 6))
        predicted = cheetah.step(state, torch.as_tensor(action), ones)
        for env, a in zip(envs, action, strict=True):
            env.step(a)
        actual = np.stack([gym_state(env) for env in envs])
        worst = max(worst, float(np.abs(predicted.numpy() - actual).max()))
    assert worst <= 1e-9
    assert predicted.dtype == torch.float64 and predicted.shape == (8, 17)


def test_a_changed_scale_changes_the_next_state_and_the_same_params_repeat(cheetah):
    generator = torch.Generator().manual_seed(1)
    state = cheetah.sample_initial_state((4,), generator)
    action = 2 * torch.rand(4, 6, generator=generator) - 1
    ones = torch.ones(4, 2)
    heavy = torch.tensor([[2.0, 1.0]]).expand(4, 2)
    damped = torch.tensor([[1.0, 2.0]]).expand(4, 2)
    base = cheetah.step(state, action, ones)
    for params in (heavy, damped):
        moved = cheetah.step(state, action, params)
        assert (moved - base).abs().amax(-1).min() > 1e-4  # every task's next state moved
    # the pool's models are rewritten back: the same parameters give the same states
    assert torch.equal(cheetah.step(state, action, ones), base)
    mixed = torch.cat((ones[:2], heavy[:2]))
    out = cheetah.step(state, action, mixed)
    assert torch.equal(out[:2], base[:2]) and torch.equal(
        out[2:], cheetah.step(state, action, heavy)[2:]
    )
    # a [tasks, steps] batch of 2 distinct tasks steps in 2 models, whatever its size
    fresh = HalfCheetahMassDamping()
    many = fresh.step(
        state.repeat(50, 1).reshape(2, 100, -1),
        action.repeat(50, 1).reshape(2, 100, -1),
        mixed[[0, 2]].repeat_interleave(100, 0).reshape(2, 100, -1),
    )
    assert len(fresh.pool) == 2 and many.shape == (2, 100, 17)
    assert torch.equal(many[0, :4], base) and torch.equal(
        many[1, :4], cheetah.step(state, action, heavy)
    )


def test_named_scales_touch_only_their_elements():
    law = LogUniform([0.5], [2.0], names=["thigh_damping"])

    class Thighs(MujocoFamily):
        def reward(self, state, action):
            return state[..., 0]

    family = Thighs(
        "HalfCheetah-v5",
        law,
        {"thigh_damping": FieldScale("dof_damping", names=("bthigh", "fthigh"))},
        exclude_qpos=["rootx"],
    )
    (model,) = family.models_for(np.array([[2.0]]))
    names = ["rootx", "rootz", "rooty", "bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot"]
    new, base = model.dof_damping, family.base.dof_damping
    scaled = {n for n, a, b in zip(names, new, base, strict=True) if a != b}
    assert np.array_equal(new[[3, 6]], 2 * base[[3, 6]])
    assert scaled == {"bthigh", "fthigh"}
    assert family.state_names[:2] == ("rootz_pos", "rooty_pos") and family.state_dim == 17
    with pytest.raises(ValueError, match="no joint 'knee'"):
        Thighs("HalfCheetah-v5", law, {"thigh_damping": FieldScale("dof_damping", ("knee",))})
    with pytest.raises(ValueError, match="field='mass'"):
        FieldScale("mass")
    with pytest.raises(ValueError, match="expected the parameter names"):
        Thighs("HalfCheetah-v5", law, {"damping": FieldScale("dof_damping")})
    with pytest.raises(ValueError, match="not a gymnasium env id"):
        Thighs("NoSuchEnv-v0", law, {"thigh_damping": FieldScale("dof_damping")})


def test_reward_is_forward_velocity_minus_the_control_cost(cheetah):
    state = torch.zeros(2, 17)
    state[:, cheetah.state_names.index("rootx_vel")] = torch.tensor([1.5, -0.5])
    action = torch.tensor([[1.0] * 6, [0.0] * 6])
    assert torch.allclose(cheetah.reward(state, action), torch.tensor([1.5 - 0.6, -0.5]))


def test_torchrl_env_specs_and_the_gymnasium_checker():
    family = make_family("halfcheetah")
    check_env_specs(TaskFamilyEnv(family, batch_size=[4]), seed=0)
    env = gym.make("iwvi/HalfCheetahMassDamping-v0")
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=0)
    assert obs.shape == (17,) and env.unwrapped.family.params.contains(
        torch.as_tensor(info["task_params"])
    )


TINY = [
    "task=halfcheetah",
    *("data.num_tasks=6", "data.num_transitions=30", "data.num_validation=2"),
    *("model.decoder_hidden=16", "vae_fit.patience=3", "vae_fit.max_epochs=8"),
    *("penalty.fit.patience=3", "penalty.fit.max_epochs=8"),
    *("ratio.fit.patience=3", "ratio.fit.max_epochs=8", "ratio.oversample=2"),
    *("sac.hidden=[16,16]", "sac.batch_size=16", "sac.warmup_transitions=40", "sac.num_envs=4"),
    *("sac.total_transitions=120", "joint.iw_iterations=1", "eval.num_tasks=4"),
    *("objective.episodes=4", "logger.backend=csv", "progress=false"),
]


@pytest.mark.slow
def test_the_main_job_on_halfcheetah_survives_a_kill_9_and_resumes(tmp_path):
    def command(run_dir):
        return [
            sys.executable,
            str(REPO / "recipes" / "joint_opt.py"),
            f"run_dir={run_dir}",
            *TINY,
            "hooks=[fault_injection:register_kill_switch]",
        ]

    reference = tmp_path / "reference"
    subprocess.run(command(reference), env=kill_env(), check=True, capture_output=True)
    killed_dir = tmp_path / "killed"
    kill_at = {fault_injection.KILL_AT_ENV: "post_planning:it2/planning"}
    killed = subprocess.run(command(killed_dir), env=kill_env(**kill_at), capture_output=True)
    assert killed.returncode == -signal.SIGKILL
    assert load_checkpoint(killed_dir / "checkpoint.pt")["completed"] > 0
    resumed = subprocess.run(command(killed_dir), env=kill_env(), capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    results = json.loads((killed_dir / "results.json").read_text())
    assert_same_results(results, json.loads((reference / "results.json").read_text()))
    assert (
        np.isfinite(results["joint_return"])
        and len(results["iterations"]["2"]["eval"]["per_task"]) == 4
    )


@pytest.mark.slow
def test_the_tutorials_mujoco_family_runs_through_the_main_job(tmp_path):
    page = REPO / "docs" / "tutorials" / "mujoco-family.md"
    files = page_files(page)
    assert set(files) == {"hopper_legs.py"}
    (tmp_path / "hopper_legs.py").write_text(files["hopper_legs.py"])
    command = [sys.executable, str(REPO / "recipes" / "joint_opt.py"), *page_command(page)]
    env = {k: v for k, v in os.environ.items() if not k.startswith("WANDB_")}
    env.update(OMP_NUM_THREADS="1", WANDB_MODE="disabled")
    done = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    results = json.loads((tmp_path / "runs/joint/custom/seed0/results.json").read_text())
    assert np.isfinite(results["joint_return"]) and np.isfinite(results["two_stage_return"])
    figures = sorted(p.name for p in (tmp_path / "runs/joint/custom/seed0/figures").iterdir())
    assert "it2_evaluation_trajectories.png" in figures
