import json
import math
import os
import subprocess
import sys

import pytest
import torch

from conftest import REPO
from iwvi.envs import LearnedBAMDP
from iwvi.evaluation import discounted_returns
from iwvi.evaluation.controllers import PendulumSwingUp, pendulum_swing_up_policy
from iwvi.evaluation.prediction import predict_behaviour
from iwvi.models import BAMDPModel
from iwvi.models.belief import GridBelief
from iwvi.tasks import ViscousPendulum


def _predict(samples=3, steps=20, seed=0, state_bound=None):
    torch.manual_seed(0)
    family, model = ViscousPendulum(), BAMDPModel(2, 1)
    params = torch.tensor([[0.0], [0.05], [0.1], [0.2]])
    belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1))
    start = torch.tensor([math.pi, 0.0])
    loc = torch.randn(4, 1)
    bamdp = LearnedBAMDP(family, model, loc, torch.zeros_like(loc), belief, state_bound)
    out = predict_behaviour(
        bamdp,
        params,
        pendulum_swing_up_policy(),
        start,
        samples=samples,
        steps=steps,
        seed=seed,
    )
    return family, params, start, out


def test_real_part_follows_the_true_dynamics_and_rewards():
    family, params, start, out = _predict()
    controller = PendulumSwingUp()
    assert torch.equal(out.real[:, 0], start.expand(4, 2))
    states = out.real[:, :-1]
    actions = controller(states)
    expected_next = family.step(states, actions, params.unsqueeze(1).expand(-1, 20, -1))
    torch.testing.assert_close(out.real[:, 1:], expected_next)
    rewards = family.reward(states, actions)
    torch.testing.assert_close(out.real_return, discounted_returns(rewards, 0.99))
    # the viscosity changes the real behaviour: tasks differ
    assert not torch.allclose(out.real[0], out.real[-1])


def test_model_samples_start_together_and_differ():
    _, _, start, out = _predict(samples=3)
    assert out.simulated.shape == (4, 3, 21, 2)
    assert torch.equal(out.simulated[:, :, 0], start.expand(4, 3, 2))
    assert not torch.allclose(out.simulated[:, 0], out.simulated[:, 1])
    summary = out.summary()
    error = out.simulated_return.mean(-1) - out.real_return
    assert summary["return_mae"] == pytest.approx(float(error.abs().mean()))
    assert len(summary["predicted_return"]) == 4


def test_same_seed_same_prediction_and_state_bound_clips():
    _, _, _, first = _predict(seed=3)
    _, _, _, again = _predict(seed=3)
    assert torch.equal(first.simulated, again.simulated)
    bound = torch.tensor([0.5, 0.5])
    _, _, _, clipped = _predict(seed=3, state_bound=bound)
    assert (clipped.simulated[:, :, 1:].abs() <= bound).all()


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="samples=0"):
        _predict(samples=0)
    family, model = ViscousPendulum(), BAMDPModel(2, 1)
    belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1))
    bamdp = LearnedBAMDP(family, model, torch.zeros(2, 1), torch.zeros(2, 1), belief)
    with pytest.raises(ValueError, match="initial_state"):
        predict_behaviour(bamdp, torch.zeros(2, 1), pendulum_swing_up_policy(), torch.zeros(3))


@pytest.mark.slow
def test_policy_evaluation_recipe_writes_predictions_and_figures(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        str(REPO / "recipes" / "policy_evaluation.py"),
        f"run_dir={tmp_path}",
        "data.num_tasks=6",
        "data.num_validation=2",
        "data.num_transitions=30",
        "model.decoder_hidden=16",
        "vae_fit.max_epochs=6",
        "ratio.fit.max_epochs=6",
        "ratio.oversample=2",
        "joint.iw_iterations=2",
        "prediction.samples=2",
        "logger.backend=csv",
        "progress=false",
    ]
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    results = json.loads((tmp_path / "results.json").read_text())
    for label in ("standard_vi", "iw_vi"):
        entry = results["prediction"][label]
        assert len(entry["real_return"]) == 6 and math.isfinite(entry["return_mae"])
    # the real behaviour does not depend on the model
    assert results["prediction"]["standard_vi"]["real_return"] == pytest.approx(
        results["prediction"]["iw_vi"]["real_return"]
    )
    names = {p.name for p in (tmp_path / "figures").glob("fig*.png")}
    assert names == {
        "fig1_standard_vi_behaviour.png",
        "fig2_iw_vi_behaviour.png",
        "fig3_log_w.png",
        "fig4_standard_vi_mu_vs_viscosity.png",
        "fig5_iw_vi_mu_vs_viscosity.png",
    }
    wrong = subprocess.run([*cmd[:2], "task=cartpole"], env=env, capture_output=True, text=True)
    assert wrong.returncode != 0 and "task='cartpole'" in wrong.stderr


def test_planned_return_error_pairs_real_and_predicted_runs_of_each_task():
    from torchrl.envs import TransformedEnv

    from iwvi.envs.belief_transform import BeliefTransform
    from iwvi.evaluation.prediction import planned_return_error
    from iwvi.evaluation.real import discounted_returns
    from iwvi.tasks import TaskFamilyEnv

    torch.manual_seed(0)
    family, model = ViscousPendulum(), BAMDPModel(2, 1)
    params = torch.tensor([[0.0], [0.1], [0.3]])
    belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1))
    policy, loc = pendulum_swing_up_policy(), torch.randn(3, 1)
    before = torch.get_rng_state()
    bamdp = LearnedBAMDP(family, model, loc, torch.zeros_like(loc), belief)
    out = planned_return_error(bamdp, params, policy, seed=4)
    assert torch.equal(torch.get_rng_state(), before)  # the global stream is untouched
    # one start per task, shared by the real and the simulated run
    assert torch.equal(out.real[:, 0], out.simulated[:, 0, 0])
    assert not torch.equal(out.real[0, 0], out.real[1, 0])  # starts drawn per task
    # the real return is that of the same policy in the same real tasks, rolled out apart
    env = TransformedEnv(
        TaskFamilyEnv(family, batch_size=[3], params=params), BeliefTransform(belief)
    )
    env.set_seed(4)
    rollout = env.rollout(family.horizon, policy, break_when_any_done=False)
    expected = discounted_returns(rollout["next", "reward"], 0.99)
    assert torch.allclose(out.real_return, expected.reshape(-1), atol=1e-4)
    summary = out.summary()
    error = torch.tensor(summary["predicted_return"]) - torch.tensor(summary["real_return"])
    assert summary["return_bias"] == pytest.approx(float(error.mean()), abs=1e-5)
