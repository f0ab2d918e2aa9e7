"""The device is configuration: every piece runs on CUDA when one is present.

These tests run only on a machine with a GPU (skipped here, where there is none).
"""

import dataclasses
import math

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from conftest import tiny_config
from iwvi.data import collect_offline_dataset
from iwvi.envs import LearnedBAMDP, SimulationBAMDPEnv
from iwvi.models import BAMDPModel
from iwvi.models.belief import GridBelief
from iwvi.planning import SACConfig, SACPlanner
from iwvi.tasks import TaskFamilyEnv, ViscousPendulum, make_family
from iwvi.trainers import RunContext, Trainer, make_run_state, programs

cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")


@cuda
def test_envs_on_cuda():
    family = ViscousPendulum()
    check_env_specs(TaskFamilyEnv(family, batch_size=[8], device="cuda"))
    model = BAMDPModel(2, 1).cuda()
    belief = GridBelief(model.decoder, torch.zeros(1, device="cuda"), torch.zeros(1, device="cuda"))
    bamdp = LearnedBAMDP(
        family, model, torch.zeros(5, 1, device="cuda"), torch.zeros(5, 1, device="cuda"), belief
    )
    sim = SimulationBAMDPEnv(bamdp, batch_size=[8])
    check_env_specs(sim)
    assert sim.rollout(3).device.type == "cuda"


@cuda
@pytest.mark.parametrize("bf16", [False, True])
def test_planner_on_cuda(bf16):
    env = TaskFamilyEnv(ViscousPendulum(), batch_size=[4], device="cuda")
    config = SACConfig(
        hidden=(16, 16),
        batch_size=8,
        warmup_transitions=16,
        total_transitions=48,
        bf16=bf16,
    )
    stats = SACPlanner(env, config).train(progress=False)
    assert stats["updates"] == 32 and math.isfinite(stats["loss_qvalue"])


@cuda
def test_trainer_end_to_end_on_cuda(tmp_path):
    config = dataclasses.replace(tiny_config(), device="cuda")  # the planner follows it
    family = make_family(config.task)
    data = collect_offline_dataset(family, 6, 30, seed=0, device="cuda")
    state = make_run_state(config, family, data)
    trainer = Trainer(programs.joint(config), state, RunContext(config, family), tmp_path)
    results = trainer.train()
    assert math.isfinite(results["joint_return"])


@cuda
def test_the_fused_update_is_captured_once_and_replayed_on_cuda():
    env = TaskFamilyEnv(ViscousPendulum(), batch_size=[4], device="cuda")
    stats = {}
    for graph in (False, True):
        config = SACConfig(
            hidden=(16, 16),
            batch_size=8,
            warmup_transitions=16,
            total_transitions=64,
            bf16=False,
            cuda_graph=graph,
        )
        planner = SACPlanner(env, config, seed=0)
        stats[graph] = planner.train(progress=False)
        assert planner.learner.captured is graph  # 3 eager warm-up updates, then the graph
        assert planner.updates == 48 and math.isfinite(stats[graph]["loss_qvalue"])
    # the same losses to rounding: the graph replays the eager update's kernels
    assert abs(stats[True]["loss_qvalue"] - stats[False]["loss_qvalue"]) < 0.1 * (
        1 + abs(stats[False]["loss_qvalue"])
    )
