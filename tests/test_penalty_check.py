"""The penalty check: û against the model's true NLL where a planned policy goes, on a run
read back from its directory."""

import json

import pytest
import torch

from conftest import TINY_OVERRIDES, compose_joint
from iwvi.evaluation import planned_penalty_check
from iwvi.objectives.penalty import transition_nll
from iwvi.trainers import RunContext, load_run
from joint_opt import run as run_recipe
from penalty_check import main as penalty_check_main


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("run") / "pendulum"
    run_recipe(compose_joint(f"run_dir={run_dir}", *TINY_OVERRIDES, "sac.total_transitions=120"))
    return run_dir


def test_load_run_restores_the_final_agent(finished_run):
    config, family, state = load_run(finished_run)
    assert config.sac.total_transitions == 120 and family.state_dim == 2
    assert state.completed > 0 and state.policy_state is not None
    results = json.loads((finished_run / "results.json").read_text())
    last = str(results["joint_iteration"])
    recorded = state.results["iterations"][last]["eval"]["mean"]
    assert recorded == pytest.approx(results["joint_return"])
    with pytest.raises(FileNotFoundError, match=r"no run_config\.yaml"):
        load_run(finished_run / "missing")


def test_check_scores_the_true_error_of_each_place(finished_run):
    config, family, state = load_run(finished_run)
    context = RunContext(config, family)
    bamdp, params = context.learned_bamdp(state), state.data["task_params"][:, 0]
    reward = context.simulated_reward(state)
    check = planned_penalty_check(
        bamdp, reward, state.h_min, params, context.policy(state), state.data
    )
    # offline: exactly the decoder's NLL of the data at z = μ_m, minus h̃_min
    expected = transition_nll(state.model, state.data, state.task_loc) - state.h_min
    torch.testing.assert_close(check.nll["offline"], expected)
    assert check.nll["offline"].min() >= -1e-4  # h̃_min is the minimum over the data
    horizon = family.horizon
    assert check.nll["real"].shape == check.nll["simulated"].shape == (6, horizon)
    summary = check.summary()
    assert 0.0 <= summary["simulated/share_above_offline_p99"] <= 1.0
    # the penalty sums are κ̃ Σ γᵗ (value + h̃_min) over the simulated steps
    discount = config.gamma ** torch.arange(horizon, dtype=torch.float32)
    paid = state.kappa * float(((check.u["simulated"] + state.h_min) * discount).sum(-1).mean())
    assert summary["simulated/penalty_paid"] == pytest.approx(paid, rel=1e-5)
    # the same seed gives the same check
    again = planned_penalty_check(
        bamdp, reward, state.h_min, params, context.policy(state), state.data
    )
    torch.testing.assert_close(again.nll["simulated"], check.nll["simulated"])


def test_a_belief_conditioned_penalty_is_refused_by_name(finished_run):
    config, family, state = load_run(finished_run)
    context = RunContext(config, family)
    state.penalty.in_keys = [*state.penalty.in_keys[:2], ("belief", "loc")]
    with pytest.raises(ValueError, match="belief"):
        planned_penalty_check(
            context.learned_bamdp(state),
            context.simulated_reward(state),
            state.h_min,
            state.data["task_params"][:, 0],
            context.policy(state),
            state.data,
        )


def test_recipe_prints_each_run_and_never_overwrites(finished_run, tmp_path, capsys):
    out = tmp_path / "check.json"
    penalty_check_main(
        [str(finished_run), "--out", str(out), "--ensemble", "2", "--ensemble-steps", "200"]
    )
    record = json.loads(out.read_text())
    summary = record["runs"][str(finished_run)]
    config = record["provenance"]["config"]
    expected = {"seed": 0, "ensemble": 2, "ensemble_steps": 200, "ensemble_lr": 1e-3}
    assert record["provenance"]["commit"] and config == expected
    printed = capsys.readouterr().out
    assert str(finished_run) in printed and "ensemble_disagreement" in printed
    assert {"kappa", "h_min", "simulated/nll_mean", "simulated/penalty_paid"} <= set(summary)
    for signal in ("u_hat", "decoder_sigma", "ensemble_disagreement", "log_ratio"):  # a joint run
        assert -1.0 <= summary[f"signals/{signal}/spearman"] <= 1.0
    # û scored as a signal is the check's own û: the same rank correlation
    assert summary["signals/u_hat/spearman"] == pytest.approx(summary["simulated/spearman"])
    before = out.read_text()
    with pytest.raises(SystemExit):
        penalty_check_main([str(finished_run), "--out", str(out)])
    for bad in (["--ensemble", "-1"], ["--ensemble-steps", "0"], ["--ensemble-lr", "0"]):
        with pytest.raises(SystemExit):
            penalty_check_main([str(finished_run), *bad])
    assert out.read_text() == before
