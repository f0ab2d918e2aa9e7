"""Reliability (issue 8): bad input, faults, determinism and run directories.

The dataset cases here extend tests/test_data.py (which covers NaN/inf, missing keys, int
actions, float done, wrong sizes, one task, flat batch, zero transitions, actions out of
bounds); the checkpoint-corruption and recipe kill tests of tests/test_trainer.py are reused,
not repeated.
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import re
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tensordict import LazyStackedTensorDict, TensorDict
from torchrl.envs.utils import RandomPolicy

import fault_injection
from conftest import (
    CONFIG_DIR,
    REPO,
    TINY_OVERRIDES,
    Interrupt,
    assert_same_results,
    kill_env,
    make_trainer,
    tiny_config,
)
from iwvi.config import (
    BoundsConfig,
    DataConfig,
    EvalConfig,
    JointConfig,
    LoggerConfig,
    PenaltyConfig,
    RatioConfig,
    RunConfig,
    SACConfig,
)
from iwvi.config.hydra import settings as run_settings
from iwvi.config.hydra import to_run_config
from iwvi.data import DatasetError, collect_offline_dataset, validate_dataset
from iwvi.evaluation import evaluate_in_real_bamdp, make_evaluation_env
from iwvi.evaluation.controllers import pendulum_swing_up_policy
from iwvi.models import BAMDPModel, ModelConfig
from iwvi.models.belief import GridBelief
from iwvi.tasks import CartpoleSwingUp, ViscousPendulum, register_family
from iwvi.trainers import FitConfig, RunContext, Trainer, make_run_state, programs
from iwvi.trainers import checkpoint as checkpoint_module
from iwvi.trainers.checkpoint import CheckpointError, load_checkpoint
from iwvi.trainers.fitting import EarlyStoppedFitter
from iwvi.trainers.run_dir import prepare_run_dir
from joint_opt import run as run_recipe


# -- 1. bad input: datasets ------------------------------------------------------------------
@pytest.fixture(scope="module")
def two_stage_reference(tmp_path_factory):
    """An uninterrupted tiny two-stage run's results (shared by the fault tests)."""
    return make_trainer(tiny_config(outer=1), tmp_path_factory.mktemp("reference")).train()


@pytest.fixture(scope="module")
def data():
    return collect_offline_dataset(ViscousPendulum(), num_tasks=4, num_transitions=6, seed=0)


def _with(data, key, value):
    data = data.clone()
    data.set(key, value)
    return data


def _lazy_tasks(data, edit):
    tasks = [data[m].clone() for m in range(data.batch_size[0])]
    tasks[1] = edit(tasks[1])
    return LazyStackedTensorDict(*tasks, stack_dim=0)


def _replace(data, key, value):
    data = data.exclude(key)
    data.set(key, value)
    return data


EXTRA_BAD_CASES = {
    "float64 observation": (
        lambda d: _with(d, "observation", d["observation"].double()),
        "'observation' has dtype torch.float64; expected a float tensor of dtype torch.float32",
    ),
    "float16 action": (
        lambda d: _with(d, "action", d["action"].half()),
        "'action' has dtype torch.float16",
    ),
    "int reward": (
        lambda d: _with(d, ("next", "reward"), d["next", "reward"].long()),
        "'next/reward' has dtype torch.int64",
    ),
    "bool task_index": (
        lambda d: _with(d, "task_index", d["task_index"].bool()),
        "'task_index' has shape .* dtype torch.bool; expected an integer tensor",
    ),
    "float task_index": (
        lambda d: _with(d, "task_index", d["task_index"].float()),
        "'task_index' .* dtype torch.float32; expected an integer tensor",
    ),
    "-inf next observation": (
        lambda d: _with(
            d,
            ("next", "observation"),
            d["next", "observation"].index_fill(1, torch.tensor([3]), -math.inf),
        ),
        "'next/observation' has 8 NaN/inf",
    ),
    "ragged transitions (lazy stack)": (
        lambda d: _lazy_tasks(d, lambda t: t[:4]),
        "different numbers of transitions \\(ragged\\)",
    ),
    "ragged state size (lazy stack)": (
        lambda d: _lazy_tasks(d, lambda t: _with(t, "observation", torch.zeros(6, 3))),
        "'observation' has shapes that differ across tasks \\(ragged\\)",
    ),
    "action is a sub-tensordict": (
        lambda d: _replace(d, "action", TensorDict(a=d["action"], batch_size=d.batch_size)),
        "missing key 'action'",
    ),
    "empty state": (
        lambda d: _with(
            _with(d, "observation", torch.zeros(4, 6, 0)),
            ("next", "observation"),
            torch.zeros(4, 6, 0),
        ),
        r"'observation' has shape \(4, 6, 0\); expected \[4, 6, S\]",
    ),
    "rewards per transition without the trailing 1": (
        lambda d: _replace(d, ("next", "reward"), d["next", "reward"][..., 0]),
        r"'next/reward' has shape \(4, 6\); expected \[4, 6, 1\]",
    ),
    "extra task dim": (
        lambda d: d.unsqueeze(0),
        "batch_size is \\(1, 4, 6\\); expected \\[M, N\\]",
    ),
    "not a tensordict": (lambda d: d.to_dict(), "must be a TensorDict, got dict"),
}


@pytest.mark.parametrize("case", sorted(EXTRA_BAD_CASES))
def test_more_bad_datasets_are_rejected_naming_the_key(case, data):
    make_bad, message = EXTRA_BAD_CASES[case]
    with pytest.raises(DatasetError, match=message):
        validate_dataset(make_bad(data), ViscousPendulum())


def test_state_size_checked_without_a_family(data):
    # without a family an empty state is still refused (sizes are checked against nothing else)
    bad = EXTRA_BAD_CASES["empty state"][0](data)
    with pytest.raises(DatasetError, match="'observation' has shape"):
        validate_dataset(bad)


def test_the_trainer_refuses_a_bad_dataset_before_any_work(data, tmp_path):
    bad = _with(data, "observation", data["observation"].double())
    config = tiny_config()
    with pytest.raises(DatasetError, match="float64"):
        make_run_state(config, ViscousPendulum(), bad)
    assert not (tmp_path / "run").exists()


# property test: random valid datasets, then one random corruption; the validator must reject
# every corrupted dataset with a DatasetError (never another exception, never accept it).
FAMILIES = {"pendulum": ViscousPendulum(), "cartpole": CartpoleSwingUp()}
FLOAT_KEYS = ["observation", "action", ("next", "observation"), ("next", "reward"), "task_params"]
ALL_KEYS = [*FLOAT_KEYS, ("next", "done"), "task_index"]


def _valid_dataset(family, m: int, n: int, seed: int) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    s, a = family.state_dim, family.action_dim
    low, high = family.action_low, family.action_high
    obs = torch.randn(m, n, s, generator=g) * 3
    return TensorDict(
        {
            "observation": obs,
            "action": low + (high - low) * torch.rand(m, n, a, generator=g),
            ("next", "observation"): obs + torch.randn(m, n, s, generator=g),
            ("next", "reward"): torch.randn(m, n, 1, generator=g),
            ("next", "done"): torch.rand(m, n, 1, generator=g) < 0.1,
            "task_params": torch.rand(m, 1, 2, generator=g).expand(m, n, 2).clone(),
            "task_index": torch.arange(m).unsqueeze(-1).expand(m, n).clone(),
        },
        batch_size=[m, n],
    )


def _non_finite(d, draw):
    key = draw(st.sampled_from(FLOAT_KEYS))
    value = d[key].clone()
    flat = value.view(-1)
    flat[draw(st.integers(0, flat.numel() - 1))] = draw(
        st.sampled_from([math.nan, math.inf, -math.inf])
    )
    return _with(d, key, value)


def _wrong_dtype(d, draw):
    key = draw(st.sampled_from(ALL_KEYS))
    if key == ("next", "done"):
        dtype = draw(st.sampled_from([torch.float32, torch.int64, torch.uint8]))
    elif key == "task_index":
        dtype = draw(st.sampled_from([torch.float32, torch.bool, torch.float64]))
    else:
        dtype = draw(st.sampled_from([torch.float64, torch.float16, torch.int64, torch.bool]))
    return _with(d, key, d[key].to(dtype))


def _missing_key(d, draw):
    return d.exclude(draw(st.sampled_from(list(_REQUIRED))))


def _wrong_trailing_size(d, draw):
    key = draw(
        st.sampled_from(
            ["observation", "action", ("next", "observation"), ("next", "reward"), ("next", "done")]
        )
    )
    value = d[key]
    size = value.shape[-1] + draw(st.sampled_from([-1, 1, 2]))
    shape = (*value.shape[:-1], size) if size >= 0 else value.shape[:-1]
    return _replace(d, key, torch.zeros(shape, dtype=value.dtype))


def _action_out_of_bounds(d, draw):
    value = d["action"].clone()
    flat = value.view(-1)
    flat[draw(st.integers(0, flat.numel() - 1))] = draw(st.sampled_from([-1.0, 1.0])) * draw(
        st.floats(1e3, 1e6)
    )
    return _with(d, "action", value)


def _too_few_tasks(d, draw):
    return d[:1]


def _no_transitions(d, draw):
    return d[:, :0]


def _wrong_batch_dims(d, draw):
    return draw(st.sampled_from([d.reshape(-1), d.unsqueeze(0), d[..., None]]))


def _ragged(d, draw):
    cut = draw(st.integers(0, d.batch_size[1] - 1))
    return _lazy_tasks(d, lambda t: t[:cut])


def _non_tensor(d, draw):
    key = draw(st.sampled_from(list(_REQUIRED)))
    replacement = draw(st.sampled_from(["sub-tensordict", "string"]))
    if replacement == "string":
        out = d.exclude(key)
        out.set_non_tensor(key, "oops")
        return out
    return _replace(d, key, TensorDict(x=d[key], batch_size=d.batch_size))


_REQUIRED = ("observation", "action", ("next", "observation"), ("next", "reward"), ("next", "done"))
CORRUPTIONS = [
    _non_finite,
    _wrong_dtype,
    _missing_key,
    _wrong_trailing_size,
    _action_out_of_bounds,
    _too_few_tasks,
    _no_transitions,
    _wrong_batch_dims,
    _ragged,
    _non_tensor,
]


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    family=st.sampled_from(sorted(FAMILIES)),
    m=st.integers(2, 5),
    n=st.integers(1, 6),
    seed=st.integers(0, 2**16),
    corruption=st.sampled_from(CORRUPTIONS),
    draw=st.data(),
)
def test_validator_property_rejects_every_corruption_with_a_dataset_error(
    family, m, n, seed, corruption, draw
):
    family = FAMILIES[family]
    valid = _valid_dataset(family, m, n, seed)
    assert validate_dataset(valid, family) is valid  # the corruption is the only defect
    bad = corruption(valid, draw.draw)
    try:
        validate_dataset(bad, family)
    except DatasetError:
        return
    except Exception as err:  # pragma: no cover - the failure the property guards against
        pytest.fail(f"{corruption.__name__}: {type(err).__name__}: {err}")
    pytest.fail(f"{corruption.__name__}: an invalid dataset was accepted")


# -- 1. bad input: configs -------------------------------------------------------------------
BAD_CONFIGS = [
    (lambda: JointConfig(alpha=1.5), "JointConfig: alpha=1.5; expected in [0, 1]"),
    (lambda: JointConfig(alpha=-0.1), "JointConfig: alpha=-0.1; expected in [0, 1]"),
    (lambda: JointConfig(outer_iterations=0), "JointConfig: outer_iterations=0; expected >= 1"),
    (lambda: JointConfig(iw_iterations=-2), "JointConfig: iw_iterations=-2; expected >= 1"),
    (lambda: PenaltyConfig(c=-0.5), "PenaltyConfig: c=-0.5; expected >= 0"),
    (lambda: ModelConfig(z_dim=0), "ModelConfig: z_dim=0; expected an integer >= 1"),
    (lambda: ModelConfig(aggregation="max"), "ModelConfig: aggregation='max'; expected one of"),
    (lambda: DataConfig(num_tasks=1), "DataConfig: num_tasks=1; expected >= 2"),
    (lambda: DataConfig(num_transitions=0), "DataConfig: num_transitions=0; expected >= 1"),
    (
        lambda: DataConfig(num_tasks=4, num_validation=4),
        "DataConfig: num_validation=4; expected in [1, num_tasks=4)",
    ),
    (lambda: FitConfig(max_epochs=0), "FitConfig: max_epochs=0; expected > 0"),
    (lambda: FitConfig(patience=-1), "FitConfig: patience=-1; expected > 0"),
    (lambda: FitConfig(min_delta=-1.0), "FitConfig: min_delta=-1.0; expected >= 0"),
    (lambda: SACConfig(total_transitions=0), "SACConfig: total_transitions=0; expected > 0"),
    (lambda: SACConfig(warmup_transitions=-1), "SACConfig: warmup_transitions=-1; expected >= 0"),
    (lambda: EvalConfig(num_tasks=0), "EvalConfig: num_tasks=0; expected >= 1"),
    (
        lambda: BoundsConfig(oracle_transitions=0),
        "BoundsConfig: oracle_transitions=0; expected > 0",
    ),
    (lambda: RatioConfig(oversample=0), "RatioConfig: oversample=0; expected >= 1"),
    (lambda: LoggerConfig(mode="sometimes"), "LoggerConfig: mode='sometimes'; expected one of"),
    (lambda: RunConfig(task="acrobot"), "RunConfig: task='acrobot'; expected one of ['cartpole'"),
    (lambda: RunConfig(variant="foo"), "RunConfig: variant='foo' for task 'pendulum'; expected"),
]


@pytest.mark.parametrize("index", range(len(BAD_CONFIGS)))
def test_bad_config_names_class_field_value_and_expectation(index):
    make, message = BAD_CONFIGS[index]
    with pytest.raises(ValueError, match=re.escape(message)):
        make()


def test_a_registered_family_is_a_valid_task_name():
    class MyPendulum(ViscousPendulum):
        name = "reliability_pendulum"

    with pytest.raises(ValueError, match="task='reliability_pendulum'"):
        RunConfig(task="reliability_pendulum")
    register_family("reliability_pendulum", MyPendulum)
    assert RunConfig(task="reliability_pendulum").task == "reliability_pendulum"


def _compose(*overrides: str):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose("joint_opt", overrides=list(overrides))


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("joint.alpha=1.5", "joint: JointConfig: alpha=1.5; expected in [0, 1]"),
        ("penalty.c=-0.1", "penalty: PenaltyConfig: c=-0.1; expected >= 0"),
        ("model.z_dim=0", "model: ModelConfig: z_dim=0; expected an integer >= 1"),
        ("sac.total_transitions=0", "sac: SACConfig: total_transitions=0; expected > 0"),
        ("vae_fit.max_epochs=0", "vae_fit: FitConfig: max_epochs=0; expected > 0"),
        ("ratio.fit.patience=0", "ratio.fit: FitConfig: patience=0; expected > 0"),
        ("data.num_transitions=-5", "data: DataConfig: num_transitions=-5; expected >= 1"),
        ("variant=foo", "RunConfig: variant='foo'"),
    ],
)
def test_recipe_config_errors_come_before_any_work(override, message, tmp_path):
    run_dir = tmp_path / "run"
    cfg = _compose(f"run_dir={run_dir}", override, "logger.backend=none")
    with pytest.raises(ValueError, match=re.escape(message)):
        run_recipe(cfg)
    assert not run_dir.exists()  # no run directory, no logger, no data collection


def test_recipe_refuses_an_unknown_task_group():
    from hydra.errors import MissingConfigException

    with pytest.raises(MissingConfigException, match="task/acrobot"):
        _compose("task=acrobot")


# -- 2. faults -------------------------------------------------------------------------------
def test_fitter_stops_at_a_nan_loss_with_name_and_epoch():
    lin = torch.nn.Linear(1, 1)
    data = TensorDict(x=torch.randn(12, 1), batch_size=[12])
    calls = {"train": 0}

    def loss(td):
        out = (lin(td["x"]) - 2 * td["x"]).pow(2).mean()
        if torch.is_grad_enabled():
            calls["train"] += 1
            if calls["train"] > 6:  # 3 steps per epoch: blows up in epoch 3
                out = out * math.nan
        return TensorDict(loss_mse=out)

    fit = EarlyStoppedFitter(
        lin, loss, FitConfig(patience=50, tasks_per_step=3), name="it1/vae", progress=False
    )
    with pytest.raises(FloatingPointError, match=r"it1/vae: training loss is nan at epoch 3"):
        fit.fit(data[:9], data[9:])
    assert all(torch.isfinite(p).all() for p in lin.parameters())  # the best state is restored


@pytest.mark.parametrize("phase", ["it1/vae", "it1/penalty", "it2/iw0/ratio"])
def test_a_nan_in_a_trainer_fit_is_reported_with_the_phase(phase, tmp_path):
    trainer = make_trainer(tiny_config(), tmp_path)

    def poison(state, p):
        if p.name == phase:
            modules = {"it1/vae": state.model, "it1/penalty": state.penalty}
            module = {**modules, "it2/iw0/ratio": state.ratio}[phase]
            with torch.no_grad():
                next(iter(module.parameters())).fill_(math.nan)

    trainer.register_op("pre_phase", poison)
    with pytest.raises(FloatingPointError, match=rf"^{phase}: training loss is nan at epoch 1"):
        trainer.train()
    state = load_checkpoint(tmp_path / "checkpoint.pt")
    assert state["phase_names"][state["completed"]] == phase  # nothing after it was recorded


def test_non_finite_model_rollouts_in_planning_are_handled_and_reported(tmp_path):
    trainer = make_trainer(tiny_config(outer=1), tmp_path)

    def blow_up(state, p):
        if p.name == "it1/planning":
            with torch.no_grad():
                state.model.decoder.out.bias[0] = math.inf

    def stop(tr, p):
        raise Interrupt

    trainer.register_op("pre_phase", blow_up)
    trainer.register_op("post_planning", stop)
    with pytest.warns(RuntimeWarning, match=r"it1/planning: \d+ simulated steps .* non-finite"):
        with pytest.raises(Interrupt):
            trainer.train()
    counts = trainer.state.results["phases"]["it1/planning"]
    assert counts["non_finite_steps"] > 0
    assert counts["diverged_steps"] >= counts["non_finite_steps"]
    planning = trainer.state.results["iterations"]["1"]["planning"]
    assert math.isfinite(planning["reward"])  # the divergence rule: the divergence reward, not NaN
    assert all(torch.isfinite(v).all() for v in trainer.state.policy_state["policy"].values())


def test_a_diverging_sac_is_caught_in_its_phase(tmp_path):
    trainer = make_trainer(tiny_config(outer=1), tmp_path)

    def nan_penalty(state, p):
        if p.name == "it1/planning":
            state.kappa = math.nan  # every simulated reward becomes NaN

    trainer.register_op("pre_phase", nan_penalty)
    with warnings.catch_warnings():  # NaN actions also make the model predictions NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        with pytest.raises(
            FloatingPointError, match="it1/planning: the planner diverged; non-finite"
        ):
            trainer.train()


def test_a_non_finite_real_return_is_caught_in_its_phase(tmp_path):
    trainer = make_trainer(tiny_config(outer=1), tmp_path)

    def nan_policy(state, p):
        if p.name == "it1/evaluation":
            networks = {k: v * math.nan for k, v in state.policy_state["policy"].items()}
            state.policy_state = {**state.policy_state, "policy": networks}

    trainer.register_op("pre_phase", nan_policy)
    with pytest.raises(
        FloatingPointError, match="it1/evaluation: the real return is not finite on 4 of 4"
    ):
        trainer.train()
    assert not (tmp_path / "results.json").exists()


class FailingLogger:
    """Stands in for a wandb logger whose every call fails."""

    calls = 0

    def log_scalar(self, *args, **kwargs):
        FailingLogger.calls += 1
        raise RuntimeError("wandb: network error")

    def log_hparams(self, *args, **kwargs):
        raise RuntimeError("wandb: network error")


def test_a_failing_logger_does_not_stop_training(tmp_path, two_stage_reference):
    config = tiny_config(outer=1)
    family = ViscousPendulum()
    data = collect_offline_dataset(
        family, config.data.num_tasks, config.data.num_transitions, seed=0
    )
    state = make_run_state(config, family, data)
    context = RunContext(config, family, logger=FailingLogger())
    trainer = Trainer(programs.two_stage(config), state, context, tmp_path / "run")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        results = trainer.train()
    assert FailingLogger.calls > 0
    assert any("wandb: network error" in str(w.message) for w in caught)
    assert_same_results(results, two_stage_reference)


def test_a_truncated_run_checkpoint_is_reported_and_no_phase_runs(tmp_path):
    trainer = make_trainer(tiny_config(outer=1), tmp_path)
    trainer.register_op(
        "post_phase",
        lambda state, p: (_ for _ in ()).throw(Interrupt) if p.name == "it1/vae" else None,
    )
    with pytest.raises(Interrupt):
        trainer.train()
    ckpt = tmp_path / "checkpoint.pt"
    ckpt.write_bytes(ckpt.read_bytes()[:-7])
    resumed = make_trainer(tiny_config(outer=1), tmp_path)
    before = {k: v.clone() for k, v in resumed.state.model.state_dict().items()}
    ran = []
    resumed.register_op("pre_phase", lambda state, p: ran.append(p.name))
    with pytest.raises(
        CheckpointError, match=re.escape(f"checkpoint {str(ckpt)!r} is corrupted or truncated")
    ):
        resumed.train()
    assert ran == [] and resumed.state.completed == 0
    assert all(torch.equal(before[k], v) for k, v in resumed.state.model.state_dict().items())


def test_an_unwritable_run_dir_fails_before_any_phase(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    run_dir = blocker / "run"  # fails for root too (chmod would not)
    trainer = make_trainer(tiny_config(outer=1), run_dir)
    ran = []
    trainer.register_op("pre_phase", lambda state, p: ran.append(p.name))
    with pytest.raises(OSError, match=re.escape(f"run directory {str(run_dir)!r} is not writable")):
        trainer.train()
    assert ran == []


def test_the_recipe_refuses_an_unwritable_run_dir_before_collecting_data(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    cfg = _compose(f"run_dir={blocker / 'run'}", "logger.backend=none")
    with pytest.raises(NotADirectoryError, match="is not writable"):
        run_recipe(cfg)


def test_a_full_disk_fails_naming_the_checkpoint_and_keeps_the_last_one(
    tmp_path, monkeypatch, two_stage_reference
):
    real_fsync, calls = os.fsync, []

    def fsync(fd):
        calls.append(fd)
        if len(calls) == 3:  # the second checkpoint (each syncs its file, then the directory)
            raise OSError(errno.ENOSPC, "No space left on device")
        real_fsync(fd)

    monkeypatch.setattr(checkpoint_module.os, "fsync", fsync)
    run_dir = tmp_path / "run"
    ckpt = run_dir / "checkpoint.pt"
    with pytest.raises(
        OSError, match=re.escape(f"could not write the checkpoint {str(ckpt)!r}")
    ) as info:
        make_trainer(tiny_config(outer=1), run_dir).train()
    assert info.value.errno == errno.ENOSPC and "disk is not full" in str(info.value)
    assert load_checkpoint(ckpt)["completed"] == 1  # the previous checkpoint is intact
    assert not list(run_dir.glob("*.tmp"))
    monkeypatch.undo()
    assert_same_results(make_trainer(tiny_config(outer=1), run_dir).train(), two_stage_reference)


def test_kill_switch_fires_at_its_hook_and_phase_only(tmp_path, monkeypatch):
    trainer = make_trainer(tiny_config(outer=1), tmp_path)
    monkeypatch.setenv(fault_injection.KILL_AT_ENV, "post_planning:it1/planning")

    def fake_kill(pid, sig):
        assert pid == os.getpid() and sig == signal.SIGKILL
        raise Interrupt

    monkeypatch.setattr(fault_injection.os, "kill", fake_kill)
    fault_injection.register_kill_switch(trainer)
    with pytest.raises(Interrupt):
        trainer.train()
    assert trainer.state.completed == 3  # bounds, it1/vae, it1/penalty; not it1/planning
    monkeypatch.setenv(fault_injection.KILL_AT_ENV, "post_planning:it9/planning")
    with pytest.raises(ValueError, match="no phase 'it9/planning'"):
        fault_injection.register_kill_switch(trainer)


KILL_OVERRIDES = [o for o in TINY_OVERRIDES if not o.startswith("sac.total_transitions")] + [
    "sac.total_transitions=120"
]
KILL_POINTS = [
    ("post_ratio_fit", "it2/iw0/ratio"),
    ("post_model_fit", "it2/iw1/vae"),
    ("post_planning", "it2/planning"),
    ("post_evaluation", "it1/evaluation"),
]


def _recipe_cmd(run_dir):
    return [
        sys.executable,
        str(REPO / "recipes" / "joint_opt.py"),
        f"run_dir={run_dir}",
        *KILL_OVERRIDES,
        "hooks=[fault_injection:register_kill_switch]",
    ]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("uninterrupted")
    subprocess.run(_recipe_cmd(run_dir), env=kill_env(), check=True, capture_output=True)
    return json.loads((run_dir / "results.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize(("point", "phase"), KILL_POINTS)
def test_kill_9_in_every_phase_type_then_the_same_command_resumes(
    point, phase, uninterrupted, tmp_path
):
    cmd = _recipe_cmd(tmp_path)
    kill_at = {fault_injection.KILL_AT_ENV: f"{point}:{phase}"}
    killed = subprocess.run(cmd, env=kill_env(**kill_at), capture_output=True)
    assert killed.returncode == -signal.SIGKILL
    state = load_checkpoint(tmp_path / "checkpoint.pt")
    assert state["phase_names"][state["completed"]] == phase  # killed inside it, before its save
    assert not (tmp_path / "results.json").exists()
    resumed = subprocess.run(cmd, env=kill_env(), capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    done = re.findall(r"\[\d+/\d+\] (\S+) done", resumed.stderr)
    assert done == state["phase_names"][state["completed"] :]  # every later phase ran, once
    results = json.loads((tmp_path / "results.json").read_text())
    assert_same_results(results, uninterrupted)


# -- 3. determinism --------------------------------------------------------------------------
@pytest.mark.slow
def test_two_joint_runs_with_one_seed_are_bit_identical(tmp_path):
    runs = []
    for name in ("a", "b"):
        trainer = make_trainer(tiny_config(outer=2), tmp_path / name)
        evaluations = []
        trainer.register_op(
            "post_evaluation", lambda state, p, ev=evaluations: ev.append(state.last_evaluation)
        )
        runs.append((trainer, trainer.train(), evaluations))
    (a, ra, eva), (b, rb, _) = runs
    assert "joint_return" in ra
    assert_same_results(ra, rb)  # every return, curve, κ̃, bound and planning statistic
    for module in ("model", "penalty", "ratio"):
        sa, sb = getattr(a.state, module).state_dict(), getattr(b.state, module).state_dict()
        assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
    pa, pb = a.state.policy_state["policy"], b.state.policy_state["policy"]
    assert pa.keys() == pb.keys() and all(torch.equal(pa[k], pb[k]) for k in pa)
    # paired across iterations: the two-stage and the joint policy met the same tasks and starts
    first, last = eva
    assert torch.equal(first.task_params, last.task_params)
    assert torch.equal(first.rollout["observation"][:, 0], last.rollout["observation"][:, 0])
    assert not torch.equal(first.per_task, last.per_task)


def test_the_evaluator_pairs_tasks_and_initial_states_across_policies():
    family = ViscousPendulum()
    model = BAMDPModel(2, 1)
    belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1))
    policies = {
        "swing_up": pendulum_swing_up_policy(),
        "random": RandomPolicy(make_evaluation_env(family, 6).action_spec),
    }
    results = {
        (name, with_belief): evaluate_in_real_bamdp(
            family, policy, belief if with_belief else None, num_tasks=6, seed=7, keep_rollout=True
        )
        for name, policy in policies.items()
        for with_belief in (False, True)
    }
    first = next(iter(results.values()))
    for result in results.values():
        assert torch.equal(result.task_params, first.task_params)
        assert torch.equal(result.rollout["observation"][:, 0], first.rollout["observation"][:, 0])
    assert not torch.equal(results["swing_up", False].per_task, results["random", False].per_task)
    other = evaluate_in_real_bamdp(
        family, policies["random"], num_tasks=6, seed=8, keep_rollout=True
    )
    assert not torch.equal(other.rollout["observation"][:, 0], first.rollout["observation"][:, 0])


# -- 4. run directories ----------------------------------------------------------------------
def _tree_digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


RECIPE_TINY = [o for o in KILL_OVERRIDES if not o.startswith("logger.")] + [
    "logger.backend=none",
    "joint.outer_iterations=1",
]


@pytest.mark.slow
def test_a_refused_run_leaves_the_earlier_run_untouched(tmp_path):
    run_dir = tmp_path / "run"
    run_recipe(_compose(f"run_dir={run_dir}", *RECIPE_TINY))
    before = _tree_digest(run_dir)
    assert {"results.json", "run_config.yaml", "checkpoint.pt"} <= before.keys()
    assert any(k.startswith("offline_data") for k in before)
    for change in ("seed=5", "data.num_tasks=8", "joint.alpha=0.5"):
        with pytest.raises(FileExistsError, match="holds a run with another config"):
            run_recipe(_compose(f"run_dir={run_dir}", *RECIPE_TINY, change))
        assert _tree_digest(run_dir) == before


@pytest.mark.slow
def test_overwrite_starts_afresh_with_its_own_data(tmp_path):
    run_dir = tmp_path / "run"
    first = run_recipe(_compose(f"run_dir={run_dir}", *RECIPE_TINY))
    second = run_recipe(_compose(f"run_dir={run_dir}", *RECIPE_TINY, "seed=5", "overwrite=true"))
    from iwvi.data import load_dataset

    data, info = load_dataset(run_dir / "offline_data")
    assert info["seed"] == 5  # not the earlier run's dataset
    fresh = collect_offline_dataset(ViscousPendulum(), 6, 30, seed=5)
    assert torch.equal(data["action"], fresh["action"])
    assert second["iterations"]["1"]["eval"] != first["iterations"]["1"]["eval"]


def test_bounds_recipe_refuses_to_overwrite_earlier_bounds(tmp_path):
    saved = tmp_path / "bounds.json"
    saved.write_text('{"oracle": {"mean": -9.0}}')
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    recipe = REPO / "recipes" / "bounds.py"
    out = subprocess.run(
        [sys.executable, str(recipe), f"run_dir={tmp_path}", "progress=false"],
        env=env,
        capture_output=True,
        text=True,
    )
    assert out.returncode != 0 and "bounds.json exists" in out.stderr
    assert saved.read_text() == '{"oracle": {"mean": -9.0}}'


@pytest.mark.slow
def test_bounds_recipe_oracle_keeps_its_best_check_and_leaves_no_progress_file(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    tiny = [
        "sac.hidden=[16,16]",
        "sac.batch_size=16",
        "sac.warmup_transitions=16",
        "sac.check_every=32",
        "bounds.oracle_transitions=96",
        "eval.num_tasks=4",
        "objective.episodes=4",
        "checkpoint_every=40",
    ]
    recipe = REPO / "recipes" / "bounds.py"
    out = subprocess.run(
        [sys.executable, str(recipe), f"run_dir={tmp_path}", "progress=false", *tiny],
        env=env,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    bounds = json.loads((tmp_path / "bounds.json").read_text())
    checks = bounds["oracle"]["checks"]
    assert (
        bounds["oracle"]["kept_transitions"] == max(checks, key=lambda c: c["mean"])["transitions"]
    )
    assert not (tmp_path / "oracle_progress.pt").exists()
    assert not (tmp_path / "bounds_starts.json").exists()
    assert bounds["provenance"]["resumes"] == []
    assert bounds["provenance"]["config"]["bounds"]["oracle_transitions"] == 96


def test_a_run_made_before_a_config_field_existed_is_resumed_not_refused(tmp_path):
    from omegaconf import OmegaConf

    cfg = _compose(f"run_dir={tmp_path}")
    run_dir = prepare_run_dir(to_run_config(cfg), run_settings(cfg))
    saved = OmegaConf.load(run_dir / "run_config.yaml")
    del saved.belief["prior"]  # as written by a version without belief.prior
    (run_dir / "run_config.yaml").write_text(OmegaConf.to_yaml(saved))
    assert prepare_run_dir(to_run_config(cfg), run_settings(cfg)) == run_dir
    other = _compose(f"run_dir={tmp_path}", "joint.alpha=0.5")
    with pytest.raises(FileExistsError, match=r"joint.alpha: 0.2 → 0.5"):
        prepare_run_dir(to_run_config(other), run_settings(other))


def test_a_run_made_before_a_behaviour_changing_default_is_refused_unless_asked_for(tmp_path):
    from omegaconf import OmegaConf

    cfg = _compose(f"run_dir={tmp_path}")
    run_dir = prepare_run_dir(to_run_config(cfg), run_settings(cfg))
    saved = OmegaConf.load(run_dir / "run_config.yaml")
    del saved.model["angle_features"]  # as written before commit b9dc89a
    del saved.vae_fit["score_initial"]
    (run_dir / "run_config.yaml").write_text(OmegaConf.to_yaml(saved))
    with pytest.raises(
        FileExistsError, match=r"model.angle_features: \(before it existed: False\)"
    ):
        prepare_run_dir(to_run_config(cfg), run_settings(cfg))
    old = _compose(
        f"run_dir={tmp_path}", "model.angle_features=false", "vae_fit.score_initial=false"
    )
    assert prepare_run_dir(to_run_config(old), run_settings(old)) == run_dir  # resumes
