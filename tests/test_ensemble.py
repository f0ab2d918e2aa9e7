"""The ensemble BAMDP model, its error signals, their calibration and the cut-off."""

import copy
import dataclasses

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from conftest import make_trainer, tiny_config
from iwvi.config import ModelConfig, PenaltyConfig, RunConfig
from iwvi.data import collect_offline_dataset
from iwvi.envs import LearnedBAMDP, SimulatedReward, SimulationBAMDPEnv
from iwvi.models import BAMDPModel
from iwvi.models.belief import GridBelief
from iwvi.models.ensemble import EnsembleSignal, disagreement
from iwvi.tasks import ViscousPendulum
from iwvi.trainers.model_fit import fit_members


def pendulum_data(seed=0, num_tasks=4, num_transitions=100):
    return collect_offline_dataset(ViscousPendulum(), num_tasks, num_transitions, seed=seed)


def bamdp_of(model, z_dim=1, tasks=4):
    belief = GridBelief(model.decoder, torch.zeros(z_dim), torch.zeros(z_dim), grid_size=16)
    loc = torch.linspace(-1, 1, tasks).unsqueeze(-1)
    return LearnedBAMDP(ViscousPendulum(), model, loc, torch.full((tasks, 1), -4.0), belief)


def test_identical_members_give_the_single_models_outputs():
    torch.manual_seed(0)
    single = BAMDPModel(2, 1)
    ensemble = BAMDPModel(2, 1, ModelConfig(ensemble=4))
    ensemble.load_state_dict(single.state_dict(), strict=False)  # the same primary decoder
    ensemble.members.load_primary(ensemble.decoder)
    s, a, z = torch.randn(50, 2), torch.randn(50, 1), torch.randn(50, 1)
    loc, log_var = ensemble.ensemble_predictions(s, a, z)
    primary = single.decoder(s, a, z)
    assert loc.shape == (4, 50, 2)
    for k in range(4):
        torch.testing.assert_close(loc[k], primary[0], rtol=0, atol=1e-6)
        torch.testing.assert_close(log_var[k], primary[1], rtol=0, atol=1e-6)
    assert disagreement(loc).max() < 1e-6
    # the simulation runs on the primary decoder: the same rollout, bit for bit
    rollouts = []
    for model in (single, ensemble):
        env = SimulationBAMDPEnv(bamdp_of(model), batch_size=[6])
        env.set_seed(3)
        torch.manual_seed(4)  # the random actions
        rollouts.append(env.rollout(20, break_when_any_done=False))
    assert torch.equal(rollouts[0]["next", "observation"], rollouts[1]["next", "observation"])
    assert torch.equal(rollouts[0]["next", "belief", "loc"], rollouts[1]["next", "belief", "loc"])


def test_bootstrapped_members_differ_and_fit_the_data():
    torch.manual_seed(0)
    data = pendulum_data()
    model = BAMDPModel(2, 1, ModelConfig(ensemble=4))
    model.members.load_primary(model.decoder)  # start identical: only the bootstraps differ
    fit = fit_members(model, data, torch.zeros(4, 1), steps=300, seed=1)
    assert fit["nll_after"] < fit["nll_before"]
    s, a = data["observation"].reshape(-1, 2), data["action"].reshape(-1, 1)
    loc, _ = model.ensemble_predictions(s, a, torch.zeros(len(s), 1))
    members = loc[1:]
    assert (members[0] - members[1]).abs().max() > 1e-3
    assert (members[1] - members[2]).abs().max() > 1e-3
    again = BAMDPModel(2, 1, ModelConfig(ensemble=4))
    again.load_state_dict(model.state_dict())
    again.members.load_primary(again.decoder)
    fit_members(again, data, torch.zeros(4, 1), steps=300, seed=1)
    assert torch.equal(again.members.hidden_weight, model.members.hidden_weight)  # seeded


def test_the_disagreement_is_larger_far_from_the_data():
    torch.manual_seed(0)
    family = ViscousPendulum()
    data = collect_offline_dataset(
        family, 4, 200, seed=2, initial_law=None, action_scale=0.3
    )  # small actions: the data stay in a small part of the state space
    model = BAMDPModel(2, 1, ModelConfig(ensemble=5, decoder_hidden=32))
    model.fit_normalization(data)
    fit_members(model, data, torch.zeros(4, 1), steps=1500, seed=0)
    signal = EnsembleSignal(model, "disagreement")
    near_s = data["observation"].reshape(-1, 2)
    near_a = data["action"].reshape(-1, 1)
    far_s = near_s * 4 + 6.0
    far_a = torch.full_like(near_a, family.action_high.item())
    z = torch.zeros(len(near_s), 1)
    with torch.no_grad():
        near = signal(near_s, near_a, z).mean()
        far = signal(far_s, far_a, z).mean()
    assert far > 3 * near


class FirstCoordinate(torch.nn.Module):
    def forward(self, observation):
        return observation[..., :1]


def test_the_cutoff_ends_exactly_the_steps_above_its_threshold():
    torch.manual_seed(0)
    model = BAMDPModel(2, 1)
    signal = TensorDictModule(FirstCoordinate(), ["observation"], ["signal"])
    reward = SimulatedReward(
        cutoff=signal, cutoff_key="signal", cutoff_threshold=0.5, cutoff_reward=-77.0
    )
    env = SimulationBAMDPEnv(bamdp_of(model), batch_size=[256], reward=reward)
    env.set_seed(0)
    td = env.reset()
    td["observation"] = torch.linspace(-1.5, 1.5, 256).unsqueeze(-1).expand(256, 2).clone()
    td["action"] = torch.zeros(256, 1)
    out = env.step(td)["next"]
    above = td["observation"][:, :1] > 0.5  # the signal reads the state before the step
    assert above.any() and (~above).any()
    assert torch.equal(out["terminated"], above)
    assert (out["reward"][above] == -77.0).all() and (out["reward"][~above] != -77.0).all()
    assert env.divergence_counts()["cut"] == int(above.sum())


def test_a_disagreement_signal_needs_an_ensemble():
    with pytest.raises(ValueError, match=r"disagreement needs model\.ensemble"):
        RunConfig(penalty=PenaltyConfig(signal="disagreement"))
    with pytest.raises(ValueError, match="cutoff_quantile"):
        PenaltyConfig(cutoff_quantile=1.5)
    with pytest.raises(ValueError, match="cutoff_quantile"):
        PenaltyConfig(cutoff_quantile=0.0)


def test_the_run_calibrates_the_signal_and_the_mm_test_pays_it(tmp_path):
    config = tiny_config(outer=1)
    config = dataclasses.replace(
        config,
        model=dataclasses.replace(config.model, ensemble=3, ensemble_steps=100),
        penalty=dataclasses.replace(config.penalty, signal="disagreement", cutoff_quantile=0.9),
    )
    trainer = make_trainer(config, tmp_path)
    results = trainer.train()
    calibration = results["iterations"]["1"]["signal"]
    assert calibration["scale"] > 0 and calibration["floor"] < 0
    assert results["phases"]["it1/vae"]["members"]["members"] == 2
    # J reads the same reward: the objective's env pays the calibrated signal and cuts
    paid = trainer.context.objective(trainer.state).env.reward
    assert paid.cutoff_threshold == calibration["threshold"]
    assert paid.coef == pytest.approx(trainer.state.kappa * calibration["scale"])
    record = results["iterations"]["1"]
    assert record["bound"]["objective"] == record["objective"]["kept"]["mean"]
    assert record["bound"]["real"] == record["eval"]["mean"]
    restored = copy.deepcopy(trainer.state)
    restored.load_agent_state(trainer.state.agent_state())
    assert restored.signal_calibration == trainer.state.signal_calibration


@pytest.mark.parametrize("quantile", [0.8, 1.0])
def test_the_cutoff_threshold_is_the_stated_quantile_of_the_offline_signal(tmp_path, quantile):
    config = tiny_config(outer=1)
    config = dataclasses.replace(
        config, penalty=dataclasses.replace(config.penalty, cutoff_quantile=quantile)
    )
    trainer = make_trainer(config, tmp_path)
    trainer.train()
    state = trainer.state
    train = state.train_data
    nv = state.num_validation
    loc = state.task_loc[nv:].unsqueeze(1).expand(*train.batch_size, -1)
    inputs = TensorDict(
        observation=train["observation"],
        action=train["action"],
        z=loc,
        task_loc=loc,
        task_log_var=state.task_log_var[nv:].unsqueeze(1).expand(*train.batch_size, -1),
        batch_size=train.batch_size,
    )
    with torch.no_grad():
        u = state.penalty(inputs)["penalty"].flatten()
    threshold = state.signal_calibration["threshold"]
    above = (u > threshold).float().mean()
    assert abs(float(above) - (1 - quantile)) < 0.02
    if quantile == 1.0:  # the largest offline value: no offline step is cut
        assert threshold == pytest.approx(float(u.max()), rel=1e-6)
