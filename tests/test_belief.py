"""Tests of the online belief updaters (docs/concepts.md, "Belief updates")."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from benchmarks.belief_reference import BruteForceBelief
from iwvi.config import BeliefConfig
from iwvi.data import collect_offline_dataset
from iwvi.envs import BeliefTransform
from iwvi.models import GaussianDynamicsNet, gaussian_log_prob
from iwvi.models.belief import (
    BeliefUpdate,
    GaussianFilterBelief,
    GridBelief,
    VariationalBelief,
    available_beliefs,
    belief_factory,
    gaussian_kl,
    register_belief,
)
from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
from iwvi.trainers.builders import make_belief

CONCEPTS = Path(__file__).resolve().parents[1] / "docs" / "concepts.md"

FAST = {
    "grid": lambda net, **kw: GridBelief(net, **kw),
    "grid-moments": lambda net, **kw: GridBelief(net, fit="moments", **kw),
    "variational": lambda net, **kw: VariationalBelief(net, **{"horizon": 20} | kw),
    "filter": lambda net, **kw: GaussianFilterBelief(net, **kw),
}
ALL = FAST | {
    "brute-force": lambda net, **kw: BruteForceBelief(
        net, horizon=20, max_iters=30, num_starts=2, num_nodes=3, **kw
    )
}


@pytest.fixture(scope="module")
def pendulum():
    """A decoder with a real latent (z = standardised viscosity), 6 fresh 100-step episodes.

    Fitted as ``studies/belief_accuracy.py`` does, on fewer data: the mean by least
    squares, the log-variance by likelihood, z perturbed by N(0, 0.1²).
    """
    family = ViscousPendulum()
    data = collect_offline_dataset(family, num_tasks=40, num_transitions=100, seed=0)
    viscosity = data["task_params"][:, 0]
    v_loc, v_scale = viscosity.mean(0), viscosity.std(0)
    state, action = data["observation"], data["action"]
    delta = (data["next", "observation"] - state).reshape(-1, 2)
    z = ((viscosity - v_loc) / v_scale).unsqueeze(1).expand(-1, 100, -1)
    torch.manual_seed(0)
    net = GaussianDynamicsNet(2, 1, 1, hidden=48)
    net.input_norm.fit(torch.cat((state, action), -1))
    state, action = state.reshape(-1, 2), action.reshape(-1, 1)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    for _ in range(300):
        noisy = (z + 0.1 * torch.randn(40, 1, 1)).reshape(-1, 1)
        loc, log_var = net(state, action, noisy)
        loss = (loc - delta).square().sum(-1).mean()
        loss = loss - gaussian_log_prob(delta, loc.detach(), log_var).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    net.requires_grad_(False)
    # fresh tasks, a uniform-random policy
    gen = torch.Generator().manual_seed(1)
    params = family.sample_params((6,), gen)
    states = [family.sample_initial_state((6,), gen)]
    actions = []
    for _ in range(100):
        actions.append(family.action_low + 4.0 * torch.rand(6, 1, generator=gen))
        states.append(family.step(states[-1], actions[-1], params))
    true_z = (params - v_loc) / v_scale
    return net, torch.stack(states, 1), torch.stack(actions, 1), true_z


def run(updater, states, actions, steps):
    belief = updater.init_state(states.shape[0])
    for t in range(steps):
        belief = updater.update(belief, states[:, t], actions[:, t], states[:, t + 1])
    return belief


@pytest.mark.parametrize("name", ALL)
def test_init_state_is_prior_and_matches_spec(name):
    net = GaussianDynamicsNet(2, 1, 2)
    updater = ALL[name](net, prior_loc=[0.5, -1.0], prior_log_var=[0.2, -0.3])
    belief = updater.init_state([3, 2])
    assert belief.batch_size == (3, 2)
    assert torch.equal(belief["loc"], torch.tensor([0.5, -1.0]).expand(3, 2, 2))
    assert torch.equal(belief["log_var"], torch.tensor([0.2, -0.3]).expand(3, 2, 2))
    spec = updater.state_spec([3, 2])
    assert spec.is_in(belief)
    assert set(spec.keys(True, True)) == set(belief.keys(True, True))


@pytest.mark.parametrize("name", ALL)
def test_update_is_batched(name, pendulum):
    """B envs in one call equal B single-env calls (and any batch shape works)."""
    net, states, actions, _ = pendulum
    updater = ALL[name](net)
    belief = run(updater, states[:4], actions[:4], 3)
    batched = updater.update(belief, states[:4, 3], actions[:4, 3], states[:4, 4])
    for i in range(4):
        single = updater.update(
            belief[i : i + 1], states[i : i + 1, 3], actions[i : i + 1, 3], states[i : i + 1, 4]
        )
        torch.testing.assert_close(batched[i : i + 1], single, rtol=1e-4, atol=1e-5)
    step = [x[:4, k].reshape(2, 2, -1) for x, k in ((states, 3), (actions, 3), (states, 4))]
    nested = updater.update(belief.reshape(2, 2), *step)
    torch.testing.assert_close(nested.reshape(4), batched, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("name", ALL)
def test_update_leaves_input_belief_untouched(name, pendulum):
    net, states, actions, _ = pendulum
    updater = ALL[name](net)
    belief = run(updater, states[:2], actions[:2], 2)
    before = belief.clone()
    updater.update(belief, states[:2, 2], actions[:2, 2], states[:2, 3])
    assert (belief == before).all()


@pytest.mark.parametrize("fit", ["reverse_kl", "moments"])
def test_grid_flat_likelihood_keeps_prior(fit):
    net = GaussianDynamicsNet(2, 1, 1)
    with torch.no_grad():
        net.hidden.weight[:, 3:] = 0.0  # the decoder ignores z
    updater = GridBelief(net, prior_loc=[0.3], prior_log_var=[-0.5], fit=fit)
    belief = updater.init_state(5)
    for _ in range(3):
        s = torch.randn(5, 2)
        belief = updater.update(belief, s, torch.randn(5, 1), s + torch.randn(5, 2))
    # moments of the prior restricted to 64 points over ±4 std: exact to ~1e-3
    tol = 1e-6 if fit == "reverse_kl" else 2e-3
    torch.testing.assert_close(belief["loc"], torch.full((5, 1), 0.3), atol=tol, rtol=0)
    torch.testing.assert_close(belief["log_var"], torch.full((5, 1), -0.5), atol=tol, rtol=0)


def test_grid_log_lik_is_the_decoder_log_prob(pendulum):
    net, states, actions, _ = pendulum
    updater = GridBelief(net, grid_size=16)
    s, a, s2 = states[:3, 0], actions[:3, 0], states[:3, 1]
    log_lik = updater.update(updater.init_state(3), s, a, s2)["log_lik"]  # shifted to max 0
    grid = updater.grid.expand(3, -1, -1)
    expected = net.log_prob(
        s.unsqueeze(1).expand(-1, 16, -1),
        a.unsqueeze(1).expand(-1, 16, -1),
        grid,
        (s2 - s).unsqueeze(1).expand(-1, 16, -1),
    )
    expected = expected - expected.amax(-1, keepdim=True)
    torch.testing.assert_close(log_lik, expected, rtol=1e-5, atol=1e-4)


def linear_gaussian_decoder(z_dim: int, noise_std: float = 0.3) -> GaussianDynamicsNet:
    """A decoder whose mean is affine in (s, a, z) and whose variance is constant.

    All hidden pre-activations stay positive (bias 20), so the ReLU is the identity; the
    likelihood is Gaussian in ``z`` and the posterior is Gaussian with a closed form.
    """
    gen = torch.Generator().manual_seed(z_dim)
    net = GaussianDynamicsNet(2, 1, z_dim, hidden=8)
    with torch.no_grad():
        net.hidden.weight.copy_(0.3 * torch.randn(8, 3 + z_dim, generator=gen))
        net.hidden.bias.fill_(20.0)
        net.out.weight.copy_(torch.randn(4, 8, generator=gen))
        net.out.weight[2:] = 0.0
        net.out.bias[2:] = 2 * math.log(noise_std)
    return net.requires_grad_(False)


def exact_diagonal_posterior(net, prior_loc, prior_log_var, state, action, delta):
    """Mean and diagonal precision of the exact (Gaussian) posterior: F's diagonal minimiser."""
    z_dim = net.z_dim
    zero = torch.zeros(*state.shape[:-1], z_dim)
    offset, log_var = net(state, action, zero)
    slopes = torch.stack(  # [E, T, s, z]: the mean is offset + slopes @ z
        [net(state, action, zero + torch.eye(z_dim)[j])[0] - offset for j in range(z_dim)], -1
    )
    noise_prec = torch.exp(-log_var).unsqueeze(-1)  # [E, T, s, 1]
    prior_prec = torch.exp(-prior_log_var)
    precision = torch.diag(prior_prec) + (slopes.transpose(-1, -2) @ (noise_prec * slopes)).sum(1)
    rhs = prior_prec * prior_loc + (
        slopes.transpose(-1, -2) @ (noise_prec.squeeze(-1) * (delta - offset)).unsqueeze(-1)
    ).squeeze(-1).sum(1)
    loc = torch.linalg.solve(precision, rhs)
    return loc, -torch.log(torch.diagonal(precision, dim1=-2, dim2=-1))


def linear_gaussian_episode(net, steps: int, envs: int = 4):
    """Independent random transitions ``(s, a, s')`` drawn from the decoder with a true z."""
    gen = torch.Generator().manual_seed(7)
    true_z = torch.randn(envs, 1, net.z_dim, generator=gen).expand(-1, steps, -1)
    state = torch.randn(envs, steps, 2, generator=gen)
    action = 4 * torch.rand(envs, steps, 1, generator=gen) - 2
    loc, log_var = net(state, action, true_z)
    delta = loc + torch.exp(0.5 * log_var) * torch.randn(loc.shape, generator=gen)
    return state, action, state + delta


# Measured after 10 steps, max over 4 envs, KL(method ‖ exact) / KL(method ‖ brute force):
# z_dim 1 — grid, variational, filter 0 / 0.053; grid-moments 0.027 / 0.13 (posterior std <
# grid spacing); brute force 0.073 / 0 (Adam's lr-limited precision). z_dim 2 — grid and
# variational 0 / 0.0016; brute force 0.0016 / 0. Not compared for z_dim 2: grid-moments (16²
# grid, KL 2.9) and the filter, whose diagonal state drops the posterior correlation (KL 6.0).
# Tolerances: about twice the measured values (1e-4 for the exact zeros).
TOLERANCES = {  # name: (vs exact, vs brute force)
    1: {
        "grid": (1e-4, 0.1),
        "grid-moments": (0.05, 0.25),
        "variational": (1e-4, 0.1),
        "filter": (1e-4, 0.1),
        "brute": (0.15, 0.0),
    },
    2: {"grid": (1e-4, 5e-3), "variational": (1e-4, 5e-3), "brute": (5e-3, 0.0)},
}


@pytest.mark.parametrize("z_dim", [1, 2])
def test_methods_match_the_exact_posterior_of_a_linear_gaussian_decoder(z_dim):
    """Each fast method against the brute force and the closed-form F minimiser (10 steps)."""
    net = linear_gaussian_decoder(z_dim)
    state, action, next_state = linear_gaussian_episode(net, 10)
    prior = {"prior_loc": torch.full((z_dim,), 0.2), "prior_log_var": torch.full((z_dim,), 0.5)}
    loc, log_var = exact_diagonal_posterior(
        net, prior["prior_loc"], prior["prior_log_var"], state, action, next_state - state
    )
    beliefs = {name: FAST[name](net, **prior) for name in TOLERANCES[z_dim] if name in FAST}
    for name, updater in beliefs.items():
        belief = updater.init_state(4)
        for t in range(10):
            belief = updater.update(belief, state[:, t], action[:, t], next_state[:, t])
        beliefs[name] = belief
    # the brute force restarts at every step: only its last step matters
    bf = BruteForceBelief(
        net, horizon=10, lr=2e-2, max_iters=2000, patience=20, num_starts=3, num_nodes=3, **prior
    )
    belief = bf.init_state(4)
    belief["history"] = TensorDict(
        state=state, action=action, delta=next_state - state, batch_size=[4, 10]
    )
    belief["count"].fill_(9)
    beliefs["brute"] = bf.update(belief, state[:, 9], action[:, 9], next_state[:, 9])
    brute = beliefs["brute"]
    for name, b in beliefs.items():
        to_exact = gaussian_kl(b["loc"], b["log_var"], loc, log_var)
        to_brute = gaussian_kl(b["loc"], b["log_var"], brute["loc"], brute["log_var"])
        tol_exact, tol_brute = TOLERANCES[z_dim][name]
        assert float(to_exact.max()) < tol_exact, (name, to_exact)
        assert float(to_brute.max()) <= tol_brute, (name, to_brute)


@pytest.mark.parametrize("name", FAST)
def test_belief_concentrates_on_true_task(name, pendulum):
    net, states, actions, true_z = pendulum
    updater = FAST[name](net, **({"horizon": 100} if name == "variational" else {}))
    belief = run(updater, states, actions, 100)
    # measured after 100 steps: error 0.245 × the prior's for every method, log_var <= -5.05
    prior_error = true_z.abs().mean()
    error = (belief["loc"] - true_z).abs().mean()
    assert error < 0.35 * prior_error
    assert bool((belief["log_var"] < -4.0).all())


def test_history_is_a_ring_buffer():
    updater = VariationalBelief(GaussianDynamicsNet(2, 1, 1), horizon=3)
    belief = updater.init_state(2)
    for k in range(5):
        s = torch.full((2, 2), float(k))
        belief = updater.update(belief, s, torch.zeros(2, 1), s + 1)
    assert belief["count"].tolist() == [5, 5]
    assert belief["history", "state"][0, :, 0].tolist() == [3.0, 4.0, 2.0]


def test_set_prior_moves_grid_and_initial_belief():
    updater = GridBelief(GaussianDynamicsNet(2, 1, 1), grid_size=8, span=2.0)
    updater.set_prior(torch.tensor([1.0]), torch.tensor([0.0]))
    assert updater.grid[[0, -1], 0].tolist() == [-1.0, 3.0]
    assert updater.init_state(1)["loc"].tolist() == [[1.0]]
    with pytest.raises(ValueError, match="prior_loc"):
        updater.set_prior(torch.zeros(2), torch.zeros(1))


def test_module_reads_and_writes_keys():
    updater = GridBelief(GaussianDynamicsNet(2, 1, 1), grid_size=8)
    module = BeliefUpdate(
        updater,
        state_key="s",
        action_key="a",
        next_state_key=("next", "s"),
        belief_key=("aug", "b"),
    )
    assert set(module.in_keys) == {
        "s",
        "a",
        ("next", "s"),
        ("aug", "b", "loc"),
        ("aug", "b", "log_var"),
        ("aug", "b", "log_lik"),
    }
    assert set(module.out_keys) == {("next", "aug", "b", k) for k in ("loc", "log_var", "log_lik")}
    td = TensorDict(s=torch.zeros(3, 2), a=torch.ones(3, 1), batch_size=[3])
    td["next", "s"] = torch.ones(3, 2)
    td["aug", "b"] = updater.init_state(3)
    out = module(td)
    expected = updater.update(td["aug", "b"], td["s"], td["a"], td["next", "s"])
    assert (out["next", "aug", "b"] == expected).all()
    assert (out["aug", "b", "loc"] == 0).all()  # the current belief is left as it was


def test_bad_arguments_raise_clear_errors():
    net1, net4 = GaussianDynamicsNet(2, 1, 1), GaussianDynamicsNet(2, 1, 4)
    with pytest.raises(ValueError, match="z_dim=4"):
        GridBelief(net4)
    for size in (0, -3, 1):
        with pytest.raises(ValueError, match="grid_size"):
            GridBelief(net1, grid_size=size)
    with pytest.raises(ValueError, match="span"):
        GridBelief(net1, span=0.0)
    with pytest.raises(ValueError, match="fit"):
        GridBelief(net1, fit="laplace")
    with pytest.raises(ValueError, match="bounds"):
        GridBelief(net1, bounds=([1.0], [0.0]))
    with pytest.raises(ValueError, match="horizon"):
        VariationalBelief(net1, horizon=0)
    with pytest.raises(ValueError, match="num_nodes"):
        GaussianFilterBelief(net1, num_nodes=1)
    with pytest.raises(ValueError, match="num_starts"):
        BruteForceBelief(net1, num_starts=0)
    with pytest.raises(ValueError, match="prior_log_var"):
        GridBelief(net1, prior_log_var=[0.0, 0.0])
    with pytest.raises(TypeError, match="decoder"):
        GridBelief(torch.nn.Linear(2, 2))
    VariationalBelief(net4)  # any z_dim for the variational updaters


def test_make_belief_builds_each_registered_kind_with_its_config_options():
    net, prior = GaussianDynamicsNet(2, 1, 2), (torch.zeros(2), torch.zeros(2))
    assert available_beliefs()[:3] == ("grid", "filter", "variational")
    grid = make_belief(BeliefConfig(grid_size=5, grid_span=2.0), net, *prior, 30)
    assert type(grid) is GridBelief and grid.num_points == 25 and grid.span == 2.0
    flt = make_belief(BeliefConfig(kind="filter", iterations=3), net, *prior, 30)
    assert type(flt) is GaussianFilterBelief and flt.num_iters == 3
    var = make_belief(BeliefConfig(kind="variational", iterations=4), net, *prior, 30)
    assert type(var) is VariationalBelief and (var.num_iters, var.horizon) == (4, 30)


def test_registry_rejects_unknown_duplicate_and_bad_entries():
    net = GaussianDynamicsNet(2, 1, 1, hidden=8)
    with pytest.raises(ValueError, match=r"belief.kind='nope'; expected one of \('grid'"):
        make_belief(BeliefConfig(kind="nope"), net, torch.zeros(1), torch.zeros(1), 30)
    with pytest.raises(ValueError, match=r"belief\.kind='nope'"):
        belief_factory("nope")
    with pytest.raises(ValueError, match="already registered"):
        register_belief("grid", VariationalBelief)
    assert belief_factory("grid").__self__ is GridBelief  # left as it was
    with pytest.raises(TypeError, match="BeliefUpdater subclass or a factory"):
        register_belief("a_module", torch.nn.Linear)
    with pytest.raises(ValueError, match="non-empty string"):
        register_belief("", GridBelief)


def test_a_registered_factory_is_a_config_kind():
    calls = []

    def coarse_grid(config, decoder, prior_loc, prior_log_var, horizon, prior_density):
        calls.append(horizon)
        return GridBelief(decoder, prior_loc, prior_log_var, grid_size=4)

    register_belief("test_coarse_grid", coarse_grid)
    register_belief("test_coarse_grid", coarse_grid, replace=True)
    net = GaussianDynamicsNet(2, 1, 1)
    config = BeliefConfig(kind="test_coarse_grid")
    assert make_belief(config, net, torch.zeros(1), torch.zeros(1), 7).num_points == 4
    assert calls == [7]


def test_docs_example_adds_a_belief_updater():
    """The "Adding a belief updater" section of docs/concepts.md runs and does what it says."""
    section = CONCEPTS.read_text().split("### Adding a belief updater", 1)[1].split("\n#", 1)[0]
    blocks = re.findall(r"^```python\n(.*?)^```$", section, re.MULTILINE | re.DOTALL)
    assert blocks
    namespace: dict = {}
    for code in blocks:
        exec(compile(code, str(CONCEPTS), "exec"), namespace)
    assert "fixed_prior" in available_beliefs()
    updater = namespace["updater"]
    assert type(updater) is namespace["FixedPriorBelief"]
    assert torch.equal(namespace["belief"]["log_var"], torch.zeros(4, 1))


def test_belief_transform_updates_through_the_updater():
    """The transform's next belief is the updater's update of the observed transition."""
    torch.manual_seed(0)
    updater = GridBelief(GaussianDynamicsNet(2, 1, 1), grid_size=8)
    env = TransformedEnv(TaskFamilyEnv(ViscousPendulum(), [3]), BeliefTransform(updater))
    assert env.transform.belief is updater
    td = env.rollout(2)
    for t in range(2):
        expected = updater.update(
            td["belief"][:, t],
            td["observation"][:, t],
            td["action"][:, t],
            td["next", "observation"][:, t],
        )
        assert (td["next", "belief"][:, t] == expected).all()
    assert not torch.equal(td["next", "belief", "loc"][:, 1], td["belief", "loc"][:, 0])
