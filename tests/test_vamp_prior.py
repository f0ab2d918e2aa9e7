"""The VampPrior option of β⁰: fit quality, the grid belief's exact mixture prior, wiring."""

import math

import pytest
import torch
from tensordict import TensorDict

from iwvi.config import (
    BeliefConfig,
    DataConfig,
    EvalConfig,
    JointConfig,
    PenaltyConfig,
    RunConfig,
    SACConfig,
)
from iwvi.data import collect_offline_dataset
from iwvi.models import (
    GaussianDynamicsNet,
    GaussianFilterBelief,
    GaussianMixture,
    GridBelief,
    ModelConfig,
    SetEncoderNet,
    aggregate_posterior_gaussian,
    gaussian_log_prob,
)
from iwvi.models.belief import gaussian_kl
from iwvi.tasks import make_family
from iwvi.trainers import FitConfig, RunContext, Trainer, fit_vamp_prior, make_run_state, programs
from iwvi.trainers.builders import make_belief


def bimodal_tasks(num_tasks: int, num_transitions: int, generator: torch.Generator):
    """Tasks of two kinds, ``Δs = c_m + noise`` with ``c_m ≈ ±2``, and narrow task
    posteriors ``N(c_m, 0.05)`` (the aggregate posterior is bimodal)."""
    sign = torch.randint(2, (num_tasks, 1), generator=generator) * 2.0 - 1.0
    loc = 2.0 * sign + 0.2 * torch.randn(num_tasks, 1, generator=generator)
    return (
        random_dataset(num_tasks, num_transitions, generator, loc),
        loc,
        loc.new_full(loc.shape, math.log(0.05)),
    )


def random_dataset(num_tasks, num_transitions, generator, shift=None):
    shape = (num_tasks, num_transitions, 1)
    obs = torch.randn(shape, generator=generator)
    delta = 0.3 * torch.randn(shape, generator=generator)
    if shift is not None:
        delta = delta + shift.unsqueeze(1)
    return TensorDict(
        observation=obs,
        action=torch.randn(shape, generator=generator),
        next=TensorDict(observation=obs + delta),
        batch_size=[num_tasks, num_transitions],
    )


def trained_encoder(data, loc, log_var, steps: int = 200) -> SetEncoderNet:
    """An encoder regressed onto the task posteriors: KL(N(loc, e^log_var) ‖ q(z|D_m))."""
    torch.manual_seed(0)
    encoder = SetEncoderNet(1, 1, 1, hidden=(16, 16), aggregation="mean")
    s, a = data["observation"], data["action"]
    delta = data["next", "observation"] - s
    optimizer = torch.optim.Adam(encoder.parameters(), lr=1e-2)
    for _ in range(steps):
        q_loc, q_log_var = encoder(s, a, delta)
        loss = gaussian_kl(loc, log_var, q_loc, q_log_var).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return encoder


def test_vamp_prior_beats_the_gaussian_on_held_out_bimodal_encodings():
    g = torch.Generator().manual_seed(0)
    data, loc, log_var = bimodal_tasks(300, 10, g)
    encoder = trained_encoder(data, loc, log_var)
    with torch.no_grad():
        loc, log_var = encoder(
            data["observation"], data["action"], data["next", "observation"] - data["observation"]
        )
    train, test = slice(100, None), slice(0, 100)  # tasks 0..99 are never seen by the fit
    mixture, result = fit_vamp_prior(
        encoder, data[train], loc[train], log_var[train], num_components=8, num_validation=40
    )
    assert result.best_valid_loss <= result.history["valid_loss"][0]
    z = loc[test] + log_var[test].mul(0.5).exp() * torch.randn(20, 100, 1, generator=g)
    g_loc, g_log_var = aggregate_posterior_gaussian(loc[train], log_var[train])
    gaussian_ll = float(gaussian_log_prob(z, g_loc, g_log_var).mean())
    vamp_ll = float(mixture(z).mean())
    assert vamp_ll > gaussian_ll + 0.3, (vamp_ll, gaussian_ll)


def test_vamp_fit_leaves_encoder_and_rng_alone():
    g = torch.Generator().manual_seed(1)
    data, loc, log_var = bimodal_tasks(20, 5, g)
    encoder = SetEncoderNet(1, 1, 1)
    before = {k: v.clone() for k, v in encoder.state_dict().items()}
    fit = FitConfig(lr=1e-2, patience=2, max_epochs=4, tasks_per_step=None)
    state = torch.random.get_rng_state()
    a, _ = fit_vamp_prior(encoder, data, loc, log_var, 3, config=fit, seed=3)
    assert torch.equal(torch.random.get_rng_state(), state)
    assert all(torch.equal(v, before[k]) for k, v in encoder.state_dict().items())
    assert all(p.requires_grad for p in encoder.parameters())
    b, _ = fit_vamp_prior(encoder, data, loc, log_var, 3, config=fit, seed=3)
    assert a.num_components == 3 and a.loc.shape == (3, 1)
    assert torch.equal(a.loc, b.loc) and torch.equal(a.log_var, b.log_var)  # seeded


def brute_force_grid_posterior(net, grid, log_prior, transitions):
    """``softmax_g(Σ_t log P̂(Δs_t | s_t, a_t, z_g) + log β⁰(z_g))``, one env."""
    log_post = log_prior(grid).clone()
    for s, a, delta in transitions:
        for g, z in enumerate(grid):
            log_post[g] += net.log_prob(s, a, z, delta)
    return torch.softmax(log_post, 0)


@pytest.mark.parametrize("z_dim", [1, 2])
def test_grid_belief_with_a_mixture_prior_is_the_brute_force_grid_posterior(z_dim):
    torch.manual_seed(z_dim)
    net = GaussianDynamicsNet(2, 1, z_dim, hidden=8)
    mixture = GaussianMixture(
        torch.randn(3, z_dim), torch.randn(3, z_dim) - 1.0, torch.tensor([0.2, 0.5, 0.3]).log()
    )
    grid_size = 32 if z_dim == 1 else 8
    updater = GridBelief(
        net, *mixture.moments(), grid_size=grid_size, fit="moments", prior_density=mixture
    )
    belief = updater.init_state(1)
    transitions = [(torch.randn(2), torch.randn(1), 0.3 * torch.randn(2)) for _ in range(4)]
    for s, a, delta in transitions:
        belief = updater.update(belief, s[None], a[None], (s + delta)[None])
    with torch.no_grad():
        prob = brute_force_grid_posterior(net, updater.grid, mixture, transitions)
    mean = prob @ updater.grid
    var = (prob @ (updater.grid - mean).square()).clamp_min(updater.grid_step.square() / 12)
    torch.testing.assert_close(belief["loc"][0], mean, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(belief["log_var"][0].exp(), var, atol=1e-5, rtol=1e-3)


def test_grid_belief_with_its_own_gaussian_as_density_matches_no_density():
    torch.manual_seed(0)
    net = GaussianDynamicsNet(2, 1, 1, hidden=8)
    loc, log_var = torch.tensor([0.3]), torch.tensor([-0.5])
    plain = GridBelief(net, loc, log_var)
    dense = GridBelief(net, loc, log_var, prior_density=GaussianMixture(loc[None], log_var[None]))
    bp, bd = plain.init_state(2), dense.init_state(2)
    for _ in range(3):
        s, a = torch.randn(2, 2), torch.randn(2, 1)
        ds = 0.2 * torch.randn(2, 2)
        bp, bd = plain.update(bp, s, a, s + ds), dense.update(bd, s, a, s + ds)
    torch.testing.assert_close(bd["loc"], bp["loc"], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(bd["log_var"], bp["log_var"], atol=1e-4, rtol=1e-4)


def test_belief_config_checks_the_prior_options():
    assert BeliefConfig().prior == "gaussian"
    with pytest.raises(ValueError, match=r"belief.prior='mixture'"):
        BeliefConfig(prior="mixture")
    with pytest.raises(ValueError, match=r"belief.pseudo_inputs=0"):
        BeliefConfig(prior="vamp", pseudo_inputs=0)
    with pytest.raises(ValueError, match=r"belief.pseudo_input_size=0"):
        BeliefConfig(prior="vamp", pseudo_input_size=0)


def test_make_belief_gives_the_mixture_to_the_grid_and_its_moments_to_the_others():
    net = GaussianDynamicsNet(2, 1, 1)
    mixture = GaussianMixture(torch.tensor([[-1.0], [1.0]]), torch.zeros(2, 1))
    loc, log_var = mixture.moments()
    grid = make_belief(BeliefConfig(prior="vamp"), net, loc, log_var, 200, mixture)
    assert isinstance(grid, GridBelief) and grid.prior_density is mixture
    assert grid.log_prior_excess.shape == (grid.num_points,)
    flt = make_belief(BeliefConfig(kind="filter", prior="vamp"), net, loc, log_var, 200, mixture)
    assert isinstance(flt, GaussianFilterBelief)
    torch.testing.assert_close(flt.init_state(1)["log_var"][0], torch.tensor([math.log(2.0)]))


def tiny_vamp_config() -> RunConfig:
    fit = FitConfig(patience=2, max_epochs=3)
    return RunConfig(
        task="pendulum",
        data=DataConfig(num_tasks=6, num_transitions=20, num_validation=2),
        model=ModelConfig(z_dim=1, decoder_hidden=16),
        vae_fit=fit,
        penalty=PenaltyConfig(fit=fit),
        belief=BeliefConfig(
            prior="vamp",
            pseudo_inputs=3,
            pseudo_input_size=5,
            prior_fit=FitConfig(lr=1e-2, patience=2, max_epochs=5, tasks_per_step=None),
        ),
        sac=SACConfig(
            hidden=(16, 16), batch_size=16, warmup_transitions=20, total_transitions=40, num_envs=2
        ),
        joint=JointConfig(outer_iterations=1),
        eval=EvalConfig(num_tasks=2),
        progress=False,
    )


def test_trainer_runs_with_a_vamp_prior_and_checkpoints_it(tmp_path):
    config = tiny_vamp_config()
    family = make_family(config.task)
    data = collect_offline_dataset(family, 6, 20, seed=0)

    def build() -> Trainer:
        state = make_run_state(config, family, data)
        return Trainer(programs.joint(config), state, RunContext(config, family), tmp_path)

    trainer = build()
    results = trainer.train()
    assert "two_stage_return" in results
    assert results["phases"]["it1/prior"]["epochs"] <= 5
    mixture = trainer.state.prior.mixture
    assert mixture.num_components == 3
    loc, log_var = mixture.moments()
    torch.testing.assert_close(trainer.state.prior.loc, loc)
    torch.testing.assert_close(trainer.state.prior.log_var, log_var)
    belief = trainer.context.belief(trainer.state)
    assert isinstance(belief, GridBelief) and belief.prior_density is mixture
    resumed = build()
    resumed.load_state_dict(trainer.state_dict())
    torch.testing.assert_close(resumed.state.prior.mixture.loc, mixture.loc)
    torch.testing.assert_close(resumed.state.prior.mixture.log_weights, mixture.log_weights)
