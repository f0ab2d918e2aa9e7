import math

import pytest
import torch
from tensordict import TensorDict

from iwvi.data import collect_offline_dataset, split_tasks
from iwvi.models import (
    BAMDPModel,
    LatentDynamicsDecoder,
    ModelConfig,
    SetEncoder,
    aggregate_posterior_gaussian,
    task_batch,
)
from iwvi.objectives import ELBOLoss, gaussian_kl_to_standard
from iwvi.tasks import ViscousPendulum
from iwvi.trainers import FitConfig, fit_vae


@pytest.fixture(scope="module")
def data():
    return collect_offline_dataset(ViscousPendulum(), num_tasks=8, num_transitions=40, seed=0)


@pytest.mark.parametrize("aggregation", ["sum", "mean", "sqrt"])
def test_encoder_is_permutation_invariant(data, aggregation):
    torch.manual_seed(0)
    encoder = SetEncoder(2, 1, 2, aggregation=aggregation)
    tasks = task_batch(data)
    out = encoder(tasks.clone())
    perm = torch.randperm(data.batch_size[1])
    shuffled = encoder(task_batch(data[:, perm]))
    torch.testing.assert_close(shuffled["z_loc"], out["z_loc"], atol=1e-6, rtol=0)
    torch.testing.assert_close(shuffled["z_log_var"], out["z_log_var"], atol=1e-6, rtol=0)
    assert out["z_loc"].shape == (8, 2)


def test_encoder_mask_ignores_padding(data):
    torch.manual_seed(0)
    encoder = SetEncoder(2, 1, 1, mask_key="mask")
    short = task_batch(data[:, :25])
    short["mask"] = torch.ones(8, 25, dtype=torch.bool)
    padded = task_batch(data.clone())
    padded["mask"] = torch.arange(40).expand(8, 40) < 25
    padded["observation"][:, 25:] = 1e3  # garbage in the padding
    torch.testing.assert_close(encoder(padded)["z_loc"], encoder(short)["z_loc"])


def test_log_var_floor_and_decoder_factorisation():
    torch.manual_seed(0)
    decoder = LatentDynamicsDecoder(2, 1, 1, hidden=48)
    net = decoder.net
    s, a, z = torch.randn(6, 2), torch.randn(6, 1), torch.randn(6, 1)
    with torch.no_grad():
        net.out.bias[2:] = -50.0
    loc, log_var = net(s, a, z)
    assert (log_var >= -8).all()
    loc2, _ = net.head(net.hidden_sa(s, a) + net.hidden_z(z))
    torch.testing.assert_close(loc, loc2)
    td = decoder(TensorDict(observation=s, action=a, z=z, batch_size=[6]))
    torch.testing.assert_close(td["delta_loc"], loc)


def test_elbo_matches_hand_computation(data):
    torch.manual_seed(0)
    model = BAMDPModel(2, 1)
    loss = ELBOLoss(model, kl_weight=1.0)
    torch.manual_seed(1)
    out = loss(data)
    # recompute by hand with the same noise
    torch.manual_seed(1)
    s, a, d = model.transitions(data)
    z_loc, z_log_var = model.encoder(s, a, d)
    z = z_loc + torch.randn_like(z_loc) * (0.5 * z_log_var).exp()
    total = 0.0
    for m in range(data.batch_size[0]):
        zm = z[m].expand(data.batch_size[1], 1)
        total += -model.decoder.log_prob(s[m], a[m], zm, d[m]).sum()
        total += gaussian_kl_to_standard(z_loc[m], z_log_var[m])
    torch.testing.assert_close(out["loss_elbo"], total / data.batch_size[0])
    # weights multiply the log-likelihood terms (eq. 14, sum form)
    weighted = data.clone()
    weighted["weight"] = torch.zeros(data.batch_size)
    torch.manual_seed(1)
    only_kl = loss(weighted)["loss_elbo"]
    torch.testing.assert_close(only_kl, gaussian_kl_to_standard(z_loc, z_log_var).mean())


def test_aggregate_posterior_moments():
    loc = torch.tensor([[0.0, 1.0], [2.0, 1.0], [4.0, 1.0]])
    log_var = torch.log(torch.tensor([[1.0, 0.5], [1.0, 0.5], [1.0, 0.5]]))
    mean, lv = aggregate_posterior_gaussian(loc, log_var)
    torch.testing.assert_close(mean, torch.tensor([2.0, 1.0]))
    # mixture variance = mean of variances + variance of means (population)
    torch.testing.assert_close(lv.exp(), torch.tensor([1.0 + 8.0 / 3.0, 0.5]))
    # Monte-Carlo check
    comp = torch.randint(3, (200_000,))
    samples = loc[comp] + torch.randn(200_000, 2) * (0.5 * log_var[comp]).exp()
    torch.testing.assert_close(samples.var(0), lv.exp(), atol=0.05, rtol=0.02)


def _fit(data, seed):
    torch.manual_seed(seed)
    model = BAMDPModel(2, 1, ModelConfig(normalize_encoder_inputs=True))
    train, valid = split_tasks(data, 2)
    result = fit_vae(model, train, valid, FitConfig(patience=5, max_epochs=30), progress=False)
    return model, result


def test_fit_is_deterministic_and_improves(data):
    model_a, res_a = _fit(data, 0)
    model_b, res_b = _fit(data, 0)
    for (ka, va), (kb, vb) in zip(
        model_a.state_dict().items(), model_b.state_dict().items(), strict=True
    ):
        assert ka == kb and torch.equal(va, vb)
    assert res_a.best_valid_loss == res_b.best_valid_loss
    assert res_a.history["valid_loss"][res_a.best_epoch - 1] < res_a.history["valid_loss"][0]
    model_c, _ = _fit(data, 1)
    assert not torch.equal(model_c.decoder.out.weight, model_a.decoder.out.weight)


def test_fitter_restores_best_snapshot(data):
    model, result = _fit(data, 0)
    from iwvi.trainers import EarlyStoppedFitter

    fitter = EarlyStoppedFitter(model, ELBOLoss(model), progress=False)
    again = float(
        sum(v for k, v in fitter.evaluate(split_tasks(data, 2)[1]).items() if k.startswith("loss"))
    )
    assert again == pytest.approx(result.best_valid_loss, rel=1e-6)


@pytest.mark.parametrize("score_initial", [True, False])
def test_fitter_keeps_a_warm_start_that_no_epoch_improves(score_initial):
    from iwvi.trainers import EarlyStoppedFitter

    lin = torch.nn.Linear(1, 1, bias=False)
    with torch.no_grad():
        lin.weight.fill_(3.0)  # already optimal for the validation tasks (y = 3x)
    x = torch.randn(40, 1)
    train = TensorDict(x=x[:30], y=-3 * x[:30], batch_size=[30])  # pulls the weight away
    valid = TensorDict(x=x[30:], y=3 * x[30:], batch_size=[10])

    def loss(td):
        return TensorDict(loss_mse=(lin(td["x"]) - td["y"]).pow(2).mean())

    config = FitConfig(lr=0.1, patience=5, tasks_per_step=None, score_initial=score_initial)
    result = EarlyStoppedFitter(lin, loss, config, progress=False).fit(train, valid)
    assert result.initial_valid_loss == pytest.approx(0.0, abs=1e-10)
    assert min(result.history["valid_loss"]) > 1e-3  # every epoch made it worse
    if score_initial:  # the warm start is kept
        assert result.best_epoch == 0 and result.epochs == 5
        assert result.best_valid_loss == result.initial_valid_loss
        assert lin.weight.item() == 3.0
    else:  # the least bad epoch is restored, worse than not fitting at all
        assert result.best_epoch == 1 and result.best_valid_loss > 1e-3
        assert lin.weight.item() < 3.0


def test_model_config_validation():
    with pytest.raises(ValueError, match="z_dim=0"):
        ModelConfig(z_dim=0)
    with pytest.raises(ValueError, match="aggregation='max'"):
        BAMDPModel(2, 1, ModelConfig(aggregation="max"))
    with pytest.raises(ValueError, match="FitConfig: patience=0"):
        FitConfig(patience=0)


def test_angle_features_make_the_model_periodic_in_the_angle_only(data):
    from iwvi.tasks import CartpoleSwingUp

    torch.manual_seed(0)
    model = BAMDPModel(2, 1, ModelConfig(), ViscousPendulum.angle_dims)  # on by default
    model.fit_normalization(data)
    turned = data.clone()
    for key in ("observation", ("next", "observation")):
        turned[key][..., 0] += 2 * math.pi * 7  # seven turns: s and s' move, Δs does not
    state, action, _ = model.transitions(data)
    z = torch.randn(*state.shape[:-1], 1)
    for a, b in zip(model.encode(data), model.encode(turned), strict=True):
        torch.testing.assert_close(a, b, atol=1e-4, rtol=1e-4)
    turned_state = turned["observation"]
    torch.testing.assert_close(
        model.decoder(state, action, z),
        model.decoder(turned_state, action, z),
        atol=1e-4,
        rtol=1e-4,
    )
    faster = state.clone()
    faster[..., 1] += 1.0  # the velocity is not an angle
    assert not torch.allclose(
        model.decoder(state, action, z)[0], model.decoder(faster, action, z)[0]
    )
    assert CartpoleSwingUp.angle_dims == (2,)
    # off, or without the angle dims, it is the raw-angle network of eqs. 3 and 11
    raw = BAMDPModel(2, 1, ModelConfig(angle_features=False), ViscousPendulum.angle_dims)
    assert BAMDPModel(2, 1).decoder.hidden.in_features == 2 + 1 + 1
    assert raw.decoder.hidden.in_features == 2 + 1 + 1
    assert model.decoder.hidden.in_features == 3 + 1 + 1
