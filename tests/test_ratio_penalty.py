"""penalty.ratio_coef: the planner also pays λ·max(log ŵ, 0) once a density ratio is fitted."""

import json

import pytest
import torch
from tensordict import TensorDict

from conftest import TINY_OVERRIDES, compose_joint
from iwvi.config import PenaltyConfig
from iwvi.models.conditioned import DensityRatioModel, PenaltyModel, RatioAugmentedPenalty
from iwvi.trainers import RunContext, load_run
from joint_opt import run as run_recipe

KEYS = ("observation", "action", "z", "task_loc", "task_log_var")


def task_pairs(batch: int = 64) -> TensorDict:
    generator = torch.Generator().manual_seed(0)
    dims = (2, 1, 1, 1, 1)
    values = {
        k: 3 * torch.randn(batch, d, generator=generator) for k, d in zip(KEYS, dims, strict=True)
    }
    return TensorDict(values, batch_size=[batch])


def test_the_charge_is_scaled_clamped_log_ratio_and_leaves_no_other_key():
    u, w = PenaltyModel(2, 1, 1), DensityRatioModel(2, 1, 1)
    with torch.no_grad():
        w.net.body[-1].bias.fill_(0.5413)  # softplus(0.5413) = 1: ŵ on both sides of 1
    td = task_pairs()
    out = RatioAugmentedPenalty(u, w, scale=3.0)(td.clone())
    log_w = w(td.clone())["ratio"].log()
    assert (log_w > 0).any() and (log_w < 0).any()  # both sides of the clamp are exercised
    expected = u(td.clone())["penalty"] + 3.0 * log_w.clamp_min(0)
    torch.testing.assert_close(out["penalty"], expected)
    assert "ratio" not in out.keys()
    torch.testing.assert_close(
        RatioAugmentedPenalty(u, w, scale=0.0)(td.clone())["penalty"], u(td.clone())["penalty"]
    )
    with pytest.raises(ValueError, match="scale"):
        RatioAugmentedPenalty(u, w, scale=-1.0)


def test_bad_ratio_coef_is_refused_by_name():
    with pytest.raises(ValueError, match=r"ratio_coef=-0\.5"):
        PenaltyConfig(ratio_coef=-0.5)
    with pytest.raises(ValueError, match=r"ratio_coef=1\.0; expected 0 when penalty\.c is 0"):
        PenaltyConfig(c=0.0, ratio_coef=1.0)


@pytest.fixture(scope="module")
def run_pair(tmp_path_factory):
    """The same tiny joint run with and without the ratio charge."""
    dirs = {}
    for coef in (0.0, 100.0):
        run_dir = dirs[coef] = tmp_path_factory.mktemp(f"ratio{coef}") / "pendulum"
        overrides = (
            *TINY_OVERRIDES,
            "sac.total_transitions=120",
            "ratio.fit.max_epochs=60",  # a ŵ fitted far enough to exceed 1 where π goes
            "ratio.fit.patience=60",
            f"penalty.ratio_coef={coef}",
        )
        run_recipe(compose_joint(f"run_dir={run_dir}", *overrides))
    return dirs


def test_the_joint_planner_pays_the_charge_and_two_stage_does_not(run_pair):
    config, family, state = load_run(run_pair[100.0])
    context = RunContext(config, family)
    assert state.ratio_fits == 2  # joint.iw_iterations=2, restored from the checkpoint
    older = {k: v for k, v in state.state_dict().items() if k != "ratio_fits"}
    state.ratio_fits = 0
    state.load_state_dict(older)  # a checkpoint from before the field: counted from results
    assert state.ratio_fits == 2
    paid = context.simulated_reward(state)
    assert isinstance(paid.penalty, RatioAugmentedPenalty)
    assert paid.penalty.scale == pytest.approx(100.0 / state.kappa)
    # a kept agent (the two-stage one holds no ŵ) is charged by the run's last ŵ as well
    kept = state.with_agent({**state.agent_state(), "ratio_weight": None})
    assert isinstance(context.simulated_reward(kept).penalty, RatioAugmentedPenalty)
    state.ratio_fits = 0  # as in the first (two-stage) iteration: no ŵ fitted yet
    assert isinstance(context.simulated_reward(state).penalty, PenaltyModel)


def test_both_sides_of_the_mm_test_pay_the_charge(run_pair):
    plain, charged = (
        json.loads((run_pair[coef] / "results.json").read_text())["iterations"]
        for coef in (0.0, 100.0)
    )
    # the first iteration plans without ŵ: the same run
    assert charged["1"]["eval"]["mean"] == pytest.approx(plain["1"]["eval"]["mean"], rel=1e-5)
    # J(π_old; old model) and J(π_old; new model) both pay λ·max(log ŵ, 0) of the last ŵ
    for key in ("objective_start", "objective_previous"):
        assert charged["2"]["mm"][key] < plain["2"]["mm"][key] - 0.01
