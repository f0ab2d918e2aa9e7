import math

import pytest
import torch
from tensordict import TensorDict

from iwvi.data import collect_offline_dataset
from iwvi.models import BAMDPModel
from iwvi.models.conditioned import DensityRatioModel, PenaltyModel
from iwvi.objectives.penalty import PenaltyLoss, kappa, min_nll, model_nll, transition_nll
from iwvi.objectives.ratio import DensityRatioLoss
from iwvi.tasks import ViscousPendulum
from iwvi.trainers import EarlyStoppedFitter, FitConfig


def test_kappa_on_hand_computed_values():
    # c (1 − γ) / (2 √(ℓ − h)): 0.1 · 0.01 / (2 · 2) = 2.5e-4
    assert kappa(3.0, -1.0, c=0.1, gamma=0.99) == pytest.approx(2.5e-4)
    assert kappa(1.25, 1.0, c=0.5, gamma=0.9) == pytest.approx(0.5 * 0.1 / (2 * 0.5))
    assert kappa(2.0, 1.0, c=0.0) == 0.0
    with pytest.raises(ValueError, match="not above h_min"):
        kappa(1.0, 1.0)
    with pytest.raises(ValueError, match=r"c=-0\.1"):
        kappa(2.0, 1.0, c=-0.1)


def _model_with_known_likelihood():
    """A decoder whose log-likelihood we can write by hand: loc = 0, log_var = 0."""
    model = BAMDPModel(2, 1)
    with torch.no_grad():
        for p in model.decoder.parameters():
            p.zero_()
    return model


def test_h_min_and_model_loss_on_hand_computed_values():
    model = _model_with_known_likelihood()
    delta = torch.tensor([[[0.0, 0.0], [1.0, 0.0]], [[0.0, 2.0], [3.0, 0.0]]])
    state = torch.zeros(2, 2, 2)
    data = TensorDict(
        {
            "observation": state,
            "action": torch.zeros(2, 2, 1),
            ("next", "observation"): state + delta,
        },
        batch_size=[2, 2],
    )
    # −log N(δ; 0, I) = ½|δ|² + log 2π   (two state dims)
    expected = 0.5 * delta.square().sum(-1) + math.log(2 * math.pi)
    z = torch.zeros(2, 1)
    torch.testing.assert_close(transition_nll(model, data, z), expected)
    assert float(min_nll(model, data, z)) == pytest.approx(math.log(2 * math.pi))
    loss = model_nll(model, data, z, torch.full((2, 1), -20.0))
    assert float(loss) == pytest.approx(float(expected.mean()), rel=1e-5)
    weight = torch.tensor([[0.0, 0.0], [0.0, 2.0]])  # all mass on the last transition
    weighted = model_nll(model, data, z, torch.full((2, 1), -20.0), weight=weight)
    assert float(weighted) == pytest.approx(float(expected[1, 1]), rel=1e-5)
    # with the KL term: KL(N(μ, e^-20) ‖ N(0, 1)) = ½(e^-20 + μ² − 1 + 20) per task; N = 2
    loc, log_var = torch.tensor([[0.0], [2.0]]), torch.full((2, 1), -20.0)
    kl = 0.5 * (math.exp(-20.0) + loc.squeeze(-1).square() - 1.0 + 20.0)
    with_kl = model_nll(model, data, loc, log_var, kl_weight=1.0 / 2)  # ν / N, the authors'
    assert float(with_kl) == pytest.approx(float(expected.mean() + kl.mean() / 2), rel=1e-5)
    with_kl = model_nll(model, data, loc, log_var, weight=weight, kl_weight=0.5)
    assert float(with_kl) == pytest.approx(float(expected[1, 1] + 0.5 * kl[1]), rel=1e-5)
    with pytest.raises(ValueError, match="kl_weight=-1"):
        model_nll(model, data, loc, log_var, kl_weight=-1.0)


def test_penalty_model_learns_the_negative_log_likelihood():
    """With identical tasks the target −log P̂ is a function of (s, a) that û must learn."""
    torch.manual_seed(0)
    family = ViscousPendulum(viscosity_range=(0.1, 0.1))
    # short episodes keep θ within a turn or two, where a 16-unit tanh net can follow sin θ
    data = collect_offline_dataset(family, num_tasks=40, num_transitions=25, seed=0)
    model = BAMDPModel(2, 1)
    data["task_loc"] = torch.zeros(40, 25, 1)
    data["task_log_var"] = torch.full((40, 25, 1), -8.0)
    penalty = PenaltyModel(2, 1, 1)
    inputs = data.select("observation", "action", "task_loc", "task_log_var")
    inputs["z"] = data["task_loc"]
    penalty.net.input_norm.fit(torch.cat([inputs[k] for k in penalty.in_keys], -1))
    loss = PenaltyLoss(penalty, model)
    with torch.no_grad():
        before = float(loss(data[:8])["loss_penalty"])
    config = FitConfig(lr=3e-3, patience=50, max_epochs=1000)
    result = EarlyStoppedFitter(penalty, loss, config, progress=False).fit(data[8:], data[:8])
    with torch.no_grad():
        target = transition_nll(model, data[:8], data["task_loc"][:8, 0])
    assert result.best_valid_loss < 0.1 * target.var().item()  # explains > 90% of the variance
    assert result.best_valid_loss < 0.1 * before
    assert all(p.grad is None for p in model.parameters())  # the decoder stayed frozen


def test_density_ratio_recovers_known_gaussian_log_ratio():
    """Offline ~ N(0, I), simulated ~ N(δ_m, I) in (s, a), meta-learned across tasks by δ_m."""
    torch.manual_seed(0)
    num_tasks, n = 16, 400
    shift = torch.linspace(-1.0, 1.0, num_tasks).view(num_tasks, 1, 1)

    def part(mean):
        x = torch.randn(num_tasks, n, 2) + mean
        return TensorDict(
            observation=x[..., :1],
            action=x[..., 1:],
            z=shift.expand(num_tasks, n, 1),
            task_loc=shift.expand(num_tasks, n, 1),
            batch_size=[num_tasks, n],
        )

    pairs = TensorDict(offline=part(0.0), simulated=part(shift), batch_size=[num_tasks])
    ratio = DensityRatioModel(1, 1, 1)
    fitter = EarlyStoppedFitter(
        ratio,
        DensityRatioLoss(ratio),
        FitConfig(lr=3e-3, patience=40, max_epochs=600),
        progress=False,
    )
    fitter.fit(pairs[::2], pairs[1::2])
    held_out = part(0.5 * shift)  # fresh points between the two densities
    estimated = ratio(held_out.copy())["ratio"].log().squeeze(-1)
    x = torch.cat((held_out["observation"], held_out["action"]), -1)
    true = (shift * x).sum(-1) - shift.squeeze(-1).square()  # log N(x; δ, I) − log N(x; 0, I)
    correlation = torch.corrcoef(torch.stack((estimated.flatten(), true.flatten())))[0, 1]
    assert correlation >= 0.95


def test_ratio_output_is_clamped_and_positive():
    ratio = DensityRatioModel(1, 1, 1, clamp=(1e-3, 10.0))
    with torch.no_grad():
        ratio.net.body[-1].bias.fill_(100.0)
    td = TensorDict(
        observation=torch.zeros(3, 1),
        action=torch.zeros(3, 1),
        z=torch.zeros(3, 1),
        task_loc=torch.zeros(3, 1),
        batch_size=[3],
    )
    assert (ratio(td)["ratio"] == 10.0).all()


def _penalised_rollout(**kwargs):
    """Seeded 20-step rollout of a small simulation env with the constant penalty 3."""
    from tensordict.nn import TensorDictModule

    from iwvi.envs import LearnedBAMDP, SimulatedReward, SimulationBAMDPEnv
    from iwvi.models.belief import GridBelief

    torch.manual_seed(0)
    model = BAMDPModel(2, 1)
    belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1), grid_size=4)
    penalty = TensorDictModule(
        lambda s: torch.full_like(s[..., :1], 3.0), ["observation"], ["penalty"]
    )
    bamdp = LearnedBAMDP(
        ViscousPendulum(),
        model,
        torch.zeros(3, 1),
        torch.zeros(3, 1),
        belief,
        torch.tensor([4.0, 6.0]),
    )
    env = SimulationBAMDPEnv(bamdp, batch_size=[32], reward=SimulatedReward(penalty, 0.5, **kwargs))
    env.set_seed(0)
    torch.manual_seed(1)
    return env.rollout(20, break_when_any_done=False)


def test_penalty_shift_and_divergence_modes_of_the_simulated_reward():
    plain = _penalised_rollout()
    shifted = _penalised_rollout(shift=1.0, divergence_mode="add")
    assert (plain["observation"] == shifted["observation"]).all()  # same trajectories
    diverged = plain["next", "terminated"].squeeze(-1)
    assert diverged.any() and (~diverged).any()
    reward = ViscousPendulum().reward(plain["observation"], plain["action"])
    r_plain, r_shifted = plain["next", "reward"].squeeze(-1), shifted["next", "reward"].squeeze(-1)
    torch.testing.assert_close(r_plain[~diverged], reward[~diverged] - 0.5 * 3.0)
    torch.testing.assert_close(r_shifted[~diverged], reward[~diverged] - 0.5 * (3.0 - 1.0))
    assert (r_plain[diverged] == -200.0).all()  # "set": the reward of a diverging step
    torch.testing.assert_close(r_shifted[diverged], reward[diverged] - 0.5 * 2.0 - 200.0)
    with pytest.raises(ValueError, match="divergence_mode='subtract'"):
        _penalised_rollout(divergence_mode="subtract")


@pytest.mark.parametrize("make", [DensityRatioModel, PenaltyModel])
def test_raw_input_option_skips_the_standardisation(make):
    keys, dims = ("observation", "action", "z", "task_loc", "task_log_var"), (2, 1, 1, 1, 1)
    td = TensorDict(
        {k: 5 + 3 * torch.randn(6, d) for k, d in zip(keys, dims, strict=True)}, batch_size=[6]
    )
    torch.manual_seed(0)
    standard = make(2, 1, 1)
    torch.manual_seed(0)
    raw = make(2, 1, 1, standardize_inputs=False)
    before = standard(td.clone())[standard.out_keys[0]]
    x = torch.cat([td[k] for k in raw.in_keys], -1)
    standard.net.fit_input_norm(x)
    raw.net.fit_input_norm(x)  # no-op
    torch.testing.assert_close(raw(td.clone())[raw.out_keys[0]], before)  # same init, raw inputs
    assert not torch.allclose(standard(td.clone())[standard.out_keys[0]], before)
    assert not any("input_norm" in k for k in raw.state_dict())
