import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from conftest import REPO, TINY_OVERRIDES, Interrupt, make_trainer, tiny_config
from iwvi.data import collect_offline_dataset
from iwvi.tasks import make_family
from iwvi.trainers import HOOK_POINTS, RunContext, Trainer, make_run_state, programs
from iwvi.trainers.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from iwvi.trainers.machine import describe_machine


@pytest.mark.parametrize("task", ["pendulum", "cartpole"])
def test_full_trainer_smoke(task, tmp_path):
    trainer = make_trainer(tiny_config(task, oracle=True), tmp_path)
    seen = []
    for point in HOOK_POINTS:
        trainer.register_op(point, lambda tr, phase, point=point: seen.append((point, phase.name)))
    results = trainer.train()
    names = [p.name for p in trainer.phases]
    assert names[:5] == ["bounds", "it1/vae", "it1/penalty", "it1/planning", "it1/evaluation"]
    assert "it2/iw1/ratio" in names and names[-1] == "it2/evaluation"
    assert {"two_stage_return", "joint_return", "paired_difference"} <= results.keys()
    assert len(results["iterations"]["2"]["eval"]["per_task"]) == 4
    for k in ("1", "2"):  # the model's error where each policy goes, on the 6 offline tasks
        error = results["iterations"][k]["return_error"]
        assert len(error["real_return"]) == len(error["predicted_return"]) == 6
        assert error["return_mae"] >= abs(error["return_bias"])
    assert {"random", "oracle"} <= results["bounds"].keys()
    assert 0 < results["iterations"]["1"]["kappa"] < 1
    # every hook point fired, with the right phases
    assert ("post_ratio_fit", "it2/iw0/ratio") in seen
    assert ("post_model_fit", "it2/iw1/vae") in seen
    assert ("post_evaluation", "it2/evaluation") in seen
    assert sum(point == "on_checkpoint" for point, _ in seen) == len(names)
    on_disk = json.loads((tmp_path / "results.json").read_text())
    assert on_disk["joint_return"] == results["joint_return"]
    # each phase names the machine it ran on and its thread time, which a sleep does not add to
    machine = describe_machine()
    assert all(results["phases"][name]["machine"] == machine for name in names)
    for name in names:
        record = results["phases"][name]
        assert 0 <= record["cpu_seconds"] <= record["seconds"] + 0.05, name
    planning = results["phases"]["it1/planning"]["cpu_seconds"]
    assert 0 < planning <= results["total_cpu_seconds"] <= results["total_seconds"] + 1


def test_thread_time_leaves_out_a_paused_phase(tmp_path):
    """A phase that waits (a paused process, a sleep) adds wall time but no thread time."""
    from dataclasses import dataclass

    from iwvi.trainers.phases import Phase

    @dataclass(frozen=True)
    class Wait(Phase):
        def run(self, state, context):
            time.sleep(0.3)
            return state

    config = tiny_config(outer=1)
    family = make_family(config.task)
    data = collect_offline_dataset(family, config.data.num_tasks, config.data.num_transitions)
    trainer = Trainer(
        [Wait("wait", 1)],
        make_run_state(config, family, data),
        RunContext(config, family),
        tmp_path,
    )
    record = trainer.train()["phases"]["wait"]
    # the 0.3 s asleep count in the wall time, not in the thread time (load only adds wall)
    assert record["seconds"] - record["cpu_seconds"] >= 0.25


def test_two_stage_is_one_outer_iteration(tmp_path):
    trainer = make_trainer(tiny_config(outer=2), tmp_path, programs.two_stage)
    assert trainer.phase_names == [p.name for p in programs.joint(tiny_config(outer=1))]
    results = trainer.train()
    assert trainer.phase_names[-1] == "it1/evaluation"
    assert "two_stage_return" in results and "joint_return" not in results


def test_policy_evaluation_program_has_no_planning():
    names = [p.name for p in programs.policy_evaluation(tiny_config(outer=2))]
    assert names == [
        "bounds",
        "it1/vae",
        "it2/iw0/ratio",
        "it2/iw0/vae",
        "it2/iw1/ratio",
        "it2/iw1/vae",
    ]


def test_building_a_belief_fits_nothing_and_each_model_fit_of_policy_evaluation_fits_beta0(
    tmp_path,
):
    config = tiny_config(outer=2)
    trainer = make_trainer(config, tmp_path, programs.policy_evaluation)
    with pytest.raises(RuntimeError, match="no β⁰ has been fitted yet"):
        trainer.context.belief(trainer.state)
    fits = [p for p in programs.policy_evaluation(config) if p.name.endswith("vae")]
    assert fits and all(p.fit_prior for p in fits)
    assert not any(getattr(p, "fit_prior", False) for p in programs.joint(config))
    bounds, first_fit = trainer.phases[:2]
    state = first_fit.run(bounds.run(trainer.state, trainer.context), trainer.context)
    mean = state.task_loc.mean(0)
    torch.testing.assert_close(state.prior.loc, mean)  # the aggregate posterior's mean
    assert trainer.context.belief(state).prior_loc.shape == mean.shape


def test_phases_can_be_composed_by_hand(tmp_path):
    """A user's own phase list: two plain fits with a custom phase between them."""
    from dataclasses import dataclass

    from iwvi.trainers.phases import FitModel, Phase

    @dataclass(frozen=True)
    class Snapshot(Phase):
        def run(self, state, context):
            state.results["loc_after_first_fit"] = state.task_loc.tolist()
            return state

    config = tiny_config(outer=1)
    family = make_family(config.task)
    data = collect_offline_dataset(family, config.data.num_tasks, config.data.num_transitions)
    phases = [FitModel("fit", 1), Snapshot("snapshot", 1), FitModel("refit", 1)]
    state = make_run_state(config, family, data)
    trainer = Trainer(phases, state, RunContext(config, family), tmp_path)
    results = trainer.train()
    assert len(results["loc_after_first_fit"]) == config.data.num_tasks
    assert results["phases"]["refit"]["epochs"] >= 1
    assert trainer.state.task_loc.tolist() != results["loc_after_first_fit"]


def test_resume_after_interruption_gives_the_same_result(tmp_path):
    reference = make_trainer(tiny_config(), tmp_path / "ref").train()
    interrupted = make_trainer(tiny_config(), tmp_path / "run")

    def stop(tr, phase):
        if phase.name == "it2/iw1/ratio":
            raise Interrupt

    interrupted.register_op("pre_phase", stop)
    with pytest.raises(Interrupt):
        interrupted.train()
    state = load_checkpoint(tmp_path / "run" / "checkpoint.pt")
    assert state["phase_names"][state["completed"] - 1] == "it2/iw0/vae"
    resumed = make_trainer(tiny_config(), tmp_path / "run")
    ran = []
    resumed.register_op("pre_phase", lambda tr, phase: ran.append(phase.name))
    results = resumed.train()
    assert ran[0] == "it2/iw1/ratio"  # finished phases were not redone
    for it in ("1", "2"):
        assert (
            results["iterations"][it]["eval"]["per_task"]
            == (reference["iterations"][it]["eval"]["per_task"])
        )
    assert results["joint_return"] == reference["joint_return"]


def test_same_seed_is_bit_identical(tmp_path):
    a = make_trainer(tiny_config(outer=1), tmp_path / "a")
    b = make_trainer(tiny_config(outer=1), tmp_path / "b")
    ra, rb = a.train(), b.train()
    assert ra["iterations"]["1"]["eval"]["per_task"] == rb["iterations"]["1"]["eval"]["per_task"]
    for (ka, va), (kb, vb) in zip(
        a.state.model.state_dict().items(), b.state.model.state_dict().items(), strict=True
    ):
        assert ka == kb and torch.equal(va, vb)


def test_checkpoint_corruption_is_detected(tmp_path):
    path = save_checkpoint({"x": torch.arange(10)}, tmp_path / "c.pt")
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])  # truncated
    with pytest.raises(CheckpointError, match="corrupted or truncated"):
        load_checkpoint(path)
    path.write_bytes(raw[:-1] + bytes([raw[-1] ^ 1]))  # one flipped bit
    with pytest.raises(CheckpointError, match="corrupted or truncated"):
        load_checkpoint(path)
    path.write_bytes(raw[:10])  # cut inside the digest header
    with pytest.raises(CheckpointError, match="corrupted or truncated"):
        load_checkpoint(path)
    path.unlink()
    with pytest.raises(CheckpointError, match="missing"):
        load_checkpoint(path)


def test_corrupted_run_checkpoint_is_reported_not_loaded(tmp_path):
    trainer = make_trainer(tiny_config(outer=1), tmp_path)

    def stop(tr, phase):
        if phase.name == "it1/penalty":
            raise Interrupt

    trainer.register_op("pre_phase", stop)
    with pytest.raises(Interrupt):
        trainer.train()
    ckpt = tmp_path / "checkpoint.pt"
    ckpt.write_bytes(ckpt.read_bytes()[:100])
    with pytest.raises(CheckpointError):
        make_trainer(tiny_config(outer=1), tmp_path).train()


def test_unknown_hook_point_rejected(tmp_path):
    trainer = make_trainer(tiny_config(outer=1), tmp_path)
    with pytest.raises(ValueError, match="hook point 'after_everything'"):
        trainer.register_op("after_everything", lambda tr, p: None)


def _recipe(run_dir, *extra):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, str(REPO / "recipes" / "joint_opt.py"), f"run_dir={run_dir}"]
    return cmd + TINY_OVERRIDES + list(extra), env


@pytest.mark.slow
def test_recipe_kill_9_and_resume_matches_uninterrupted(tmp_path):
    cmd, env = _recipe(tmp_path / "ref")
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    reference = json.loads((tmp_path / "ref" / "results.json").read_text())

    cmd, env = _recipe(tmp_path / "run")
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ckpt = tmp_path / "run" / "checkpoint.pt"
    deadline = time.time() + 120
    while time.time() < deadline:  # kill once some phases are checkpointed
        if ckpt.exists():
            try:
                if load_checkpoint(ckpt)["completed"] >= 5:
                    break
            except CheckpointError:
                pass
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (tmp_path / "run" / "results.json").exists()
    done_before = load_checkpoint(ckpt)["completed"]
    assert 5 <= done_before < 12
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    resumed = json.loads((tmp_path / "run" / "results.json").read_text())
    for it in ("1", "2"):
        assert resumed["iterations"][it]["eval"] == reference["iterations"][it]["eval"]


@pytest.mark.slow
def test_recipe_refuses_a_run_dir_of_another_config(tmp_path):
    cmd, env = _recipe(tmp_path / "run", "joint.outer_iterations=1")
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    cmd, env = _recipe(tmp_path / "run", "joint.outer_iterations=1", "seed=5")
    out = subprocess.run(cmd, env=env, capture_output=True, text=True)
    assert out.returncode != 0 and "holds a run with another config" in out.stderr


def test_final_ratio_refit_adds_one_ratio_fit_before_the_penalty():
    config = tiny_config(outer=2)
    config.joint.final_ratio_refit = True
    names = [p.name for p in programs.joint(config)]
    assert names[names.index("it2/iw1/vae") + 1 : names.index("it2/penalty")] == ["it2/iw2/ratio"]
    assert [p.name for p in programs.policy_evaluation(config)][-1] == "it2/iw2/ratio"


@pytest.mark.slow
def test_each_preset_runs_through_the_main_job_at_tiny_budgets(tmp_path):
    runs = {
        "default": ["sac.check_every=100", "objective.episodes=8"],
        # at these budgets the decoder's NLL is positive and ŵ small, so the authors' ℓ̃ (the
        # mean of ŵ·ℓ) falls below h̃_min: κ̃ is undefined (tests/test_paper_preset.py); the
        # rest of preset=paper runs as it is
        "paper": ["preset=paper", "penalty.model_loss_weighting=per_task"],
    }
    results = {}
    for preset, extra in runs.items():
        cmd, env = _recipe(tmp_path / preset, *extra)
        subprocess.run(cmd, env=env, check=True, capture_output=True)
        results[preset] = json.loads((tmp_path / preset / "results.json").read_text())
    paper, default = results["paper"], results["default"]
    # paper: the weighted fits keep their last epoch, one more ratio fit, no selection, no MM
    for name in ("it2/iw0/vae", "it2/iw1/vae", "it2/iw0/ratio"):
        assert paper["phases"][name]["kept_epoch"] == paper["phases"][name]["epochs"]
    assert "it2/iw2/ratio" in paper["phases"] and "it2/iw2/ratio" not in default["phases"]
    assert "objective" not in paper["iterations"]["2"] and "mm" not in paper["iterations"]["2"]
    # default: the best checked iterate is returned, and the MM step was taken
    checks = default["iterations"]["2"]["objective"]
    assert checks["checks"][0]["transitions"] == 0  # the warm start is the first check
    assert checks["kept"]["mean"] == max(c["mean"] for c in checks["checks"])
    assert isinstance(default["iterations"]["2"]["mm"]["accepted"], bool)
