"""penalty.ratio_coef: the planner also pays λ·max(log ŵ, 0) once a density ratio is fitted."""

import json

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import ExplorationType, TransformedEnv, set_exploration_type

from conftest import TINY_OVERRIDES, compose_joint
from iwvi.config import PenaltyConfig
from iwvi.envs import BeliefTransform, SimulatedReward
from iwvi.evaluation import planned_penalty_check
from iwvi.evaluation.prediction import mean_latent_env
from iwvi.models.conditioned import DensityRatioModel, PenaltyModel
from iwvi.tasks import TaskFamilyEnv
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


def test_the_charge_is_its_own_term_scaled_clamped_log_ratio():
    u, w = PenaltyModel(2, 1, 1), DensityRatioModel(2, 1, 1)
    with torch.no_grad():
        w.net.body[-1].bias.fill_(0.5413)  # softplus(0.5413) = 1: ŵ on both sides of 1
    td = task_pairs()
    paid = SimulatedReward(u, coef=0.2, shift=0.5, ratio=w, ratio_coef=3.0)
    terms = paid.terms(td)
    log_w = w(td.clone())["ratio"].log()
    assert (log_w > 0).any() and (log_w < 0).any()  # both sides of the clamp are exercised
    torch.testing.assert_close(terms["charge"], 3.0 * log_w.clamp_min(0))
    torch.testing.assert_close(terms["penalty"], 0.2 * (u(td.clone())["penalty"] - 0.5))
    torch.testing.assert_close(paid.cost(td), terms["penalty"] + terms["charge"])
    assert set(td.keys()) == set(KEYS)  # the modules wrote nothing into the steps
    uncharged = SimulatedReward(u, coef=0.2, shift=0.5, ratio=w, ratio_coef=0.0)
    assert not uncharged.charged and bool((uncharged.terms(td)["charge"] == 0).all())
    with pytest.raises(ValueError, match="ratio_coef"):
        SimulatedReward(u, coef=0.2, ratio=w, ratio_coef=-1.0)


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
    assert paid.charged and paid.ratio is state.ratio and paid.ratio_coef == 100.0
    assert paid.penalty is state.penalty and paid.coef == state.kappa
    # a kept agent (the two-stage one holds no ŵ) is charged by the run's last ŵ as well
    kept = state.with_agent({**state.agent_state(), "ratio_weight": None})
    assert context.simulated_reward(kept).charged
    assert not context.simulated_reward(state, penalised=False).penalised
    state.ratio_fits = 0  # as in the first (two-stage) iteration: no ŵ fitted yet
    assert not context.simulated_reward(state).charged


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


def test_the_penalty_checks_paid_penalty_is_what_the_planners_env_charged(run_pair):
    """With the ratio charge on: the check's per-step payment equals the known reward minus
    the reward the planner's own simulation env paid at the same steps."""
    config, family, state = load_run(run_pair[100.0])
    context = RunContext(config, family)
    reward = context.simulated_reward(state)
    bamdp, policy = context.learned_bamdp(state), context.policy(state)
    params = state.data["task_params"][:, 0]
    check = planned_penalty_check(bamdp, reward, state.h_min, params, policy, state.data, seed=3)
    assert float(check.charge.sum()) > 0  # the charge was paid somewhere
    # the same rollout, in an env that pays the planner's reward
    env = mean_latent_env(bamdp, 1, reward=reward)
    with torch.random.fork_rng(devices=[]), set_exploration_type(ExplorationType.DETERMINISTIC):
        torch.manual_seed(3)
        real = TransformedEnv(
            TaskFamilyEnv(family, batch_size=[bamdp.num_tasks], params=params),
            BeliefTransform(bamdp.belief),
        )
        real.set_seed(3)
        env.set_seed(3)
        start = real.reset()
        sim_start = env.reset()
        sim_start["observation"] = start["observation"].clone()
        sim = env.rollout(
            family.horizon,
            policy,
            tensordict=sim_start,
            auto_reset=False,
            break_when_any_done=False,
        )
    action = family.clip_action(sim["action"])
    known = family.transition_reward(sim["observation"], action, sim["next", "observation"])
    charged = known - sim["next", "reward"].squeeze(-1)
    kept = ~sim["next", "terminated"].squeeze(-1)  # diverged steps pay the divergence rule
    torch.testing.assert_close(charged[kept], check.paid[kept], rtol=1e-4, atol=1e-4)
    discount = config.gamma ** torch.arange(family.horizon, dtype=torch.float32)
    paid = float((check.paid * discount).sum(-1).mean())
    assert check.summary()["simulated/penalty_paid"] == pytest.approx(paid, rel=1e-5)
