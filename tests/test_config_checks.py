"""Config checks (issue 17): each bad case is a named error before any run-directory write."""

from __future__ import annotations

import re

import pytest

from conftest import TINY_OVERRIDES, compose_joint
from iwvi.config.hydra import to_run_config
from iwvi.config_checks import check_device, check_run_config
from iwvi.data import collect_offline_dataset, save_dataset
from iwvi.tasks import ViscousPendulum
from joint_opt import run as run_recipe

CASES = {
    "+key typo": (
        ["+vae_fit.lrr=0.1"],
        "unknown config key 'vae_fit.lrr' (a +key/++key addition that nothing reads); "
        "did you mean 'vae_fit.lr'?",
    ),
    "++key typo": (["++sac.totl_transitions=5"], "did you mean 'sac.total_transitions'?"),
    "+key at the top": (["+sed=3"], "unknown config key 'sed' (a +key/++key addition"),
    "+nested dict": (["+data.extra.x=1"], "unknown config key 'data.extra'"),
    "device=banana": (["device=banana"], "device='banana' is not a torch device"),
    "absent cuda": (["device=cuda:7"], "device='cuda:7' is not available"),
    "meta device": (["device=meta"], "device='meta' has type 'meta'"),
    "warm-up without updates": (
        ["sac.warmup_transitions=400"],
        "sac: warmup_transitions=400 >= total_transitions=400: every step would be a random "
        "warm-up step and the planner would never update",
    ),
    "oracle warm-up without updates": (
        ["bounds.oracle=true", "bounds.oracle_transitions=40"],
        "warmup_transitions=40 >= bounds.oracle_transitions=40",
    ),
    "num_tasks vs data.path": (["data.num_tasks=7"], "data.num_tasks=7 but the dataset at "),
    "num_transitions vs data.path": (
        ["data.num_transitions=20"],
        "has 30 transitions per task; set data.num_transitions=30",
    ),
    "action_scale vs data.path": (
        ["data.action_scale=0.5"],
        "data.action_scale=0.5 shapes collected data, but data.path=",
    ),
    "action_scale out of range": (["data.action_scale=2.0"], "action_scale"),
    "initial box vs data.path": (
        ["data.initial_low=[3,-1]", "data.initial_high=[3.3,1]"],
        "data.initial_low=[3.0, -1.0] shapes collected data, but data.path=",
    ),
    "initial box without its upper corner": (
        ["data.initial_low=[3,-1]"],
        "initial_high=None; expected given together with initial_low",
    ),
    "initial box of the wrong size": (
        ["data.initial_low=[3,-1,0]", "data.initial_high=[3.3,1,1]"],
        "initial_low=[3.0, -1.0, 0.0]; expected 2 bounds, one per state dimension",
    ),
    "initial box upside down": (
        ["data.initial_low=[3,-1]", "data.initial_high=[2,1]"],
        "each >= its lower bound",
    ),
}


@pytest.fixture(scope="module")
def dataset_path(tmp_path_factory):
    data = collect_offline_dataset(ViscousPendulum(), num_tasks=6, num_transitions=30, seed=0)
    return save_dataset(data, tmp_path_factory.mktemp("data") / "ds")


@pytest.mark.parametrize("case", sorted(CASES))
def test_each_bad_config_is_named_before_the_run_directory_exists(case, dataset_path, tmp_path):
    overrides, message = CASES[case]
    run_dir = tmp_path / "run"
    data = [f"data.path={dataset_path}"] if "data.path" in case else []
    cfg = compose_joint(f"run_dir={run_dir}", *TINY_OVERRIDES, *data, *overrides)
    with pytest.raises(ValueError, match=re.escape(message)):
        run_recipe(cfg)
    assert not run_dir.exists()  # no run directory, no logger, no data collection


def test_a_dataset_of_the_configured_sizes_passes(dataset_path, tmp_path):
    cfg = compose_joint(f"run_dir={tmp_path}", *TINY_OVERRIDES, f"data.path={dataset_path}")
    check_run_config(cfg, to_run_config(cfg))  # no error


def test_a_cpu_device_is_accepted_in_every_spelling():
    assert {check_device(d).type for d in ("cpu", "cpu:0")} == {"cpu"}


@pytest.mark.slow
def test_a_dataset_without_the_true_parameters_runs_through_the_main_job(tmp_path):
    data = collect_offline_dataset(ViscousPendulum(), num_tasks=6, num_transitions=30, seed=0)
    path = save_dataset(data.exclude("task_params"), tmp_path / "no_params")
    run_dir = tmp_path / "run"
    overrides = [o for o in TINY_OVERRIDES if not o.startswith("sac.total_transitions")]
    cfg = compose_joint(
        f"run_dir={run_dir}", *overrides, "sac.total_transitions=120", f"data.path={path}"
    )
    results = run_recipe(cfg)
    assert set(results["iterations"]) == {"1", "2"} and "joint_return" in results
    # the analyses that need the truth are skipped, not failed
    assert all("return_error" not in it for it in results["iterations"].values())
    assert "encoder_spearman" not in results
    assert (run_dir / "figures" / "it2_evaluation_trajectories.png").exists()
