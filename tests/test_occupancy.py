"""The simulated occupancy sampler against the analytic truncated discounted occupancy."""

import pytest
import torch
from tensordict.nn import TensorDictModule

from iwvi.envs import LearnedBAMDP
from iwvi.envs.occupancy import collect_simulated_occupancy
from iwvi.models import BAMDPModel
from iwvi.models.belief import GridBelief
from iwvi.tasks import ViscousPendulum

GAMMA, HORIZON, EARLY = 0.99, 200, 30


def occupancy_stats(gamma: float, horizon: int) -> tuple[float, float]:
    """Mean step index and share of steps < EARLY under p(t) ∝ γ^t, t < horizon."""
    t = torch.arange(horizon, dtype=torch.float64)
    p = gamma**t / (gamma**t).sum()
    return float((p * t).sum()), float(p[:EARLY].sum())


def window_stats(gamma: float, horizon: int) -> tuple[float, float]:
    """The same for the window scheme: the episode age over a horizon-long window of one
    sub-env that restarts after each stop (exact recursion over the age distribution)."""
    age = torch.zeros(horizon, dtype=torch.float64)
    age[0] = 1.0
    total = torch.zeros_like(age)
    for _ in range(horizon):
        total += age
        nxt = torch.zeros_like(age)
        nxt[1:] = gamma * age[:-1]
        nxt[0] = (1 - gamma) * age[:-1].sum() + age[-1]
        age = nxt
    p = total / total.sum()
    t = torch.arange(horizon, dtype=torch.float64)
    return float((p * t).sum()), float(p[:EARLY].sum())


def test_analytic_values_are_the_issues():
    mean, early = occupancy_stats(GAMMA, HORIZON)
    assert mean == pytest.approx(68.06, abs=0.01) and early == pytest.approx(0.3006, abs=1e-4)
    mean, early = window_stats(GAMMA, HORIZON)
    assert mean == pytest.approx(56.13, abs=0.01) and early == pytest.approx(0.3713, abs=1e-4)


@pytest.fixture(scope="module")
def parts():
    model = BAMDPModel(2, 1)
    for p in model.decoder.parameters():  # Δs ~ N(0, I): finite, never diverges
        p.data.zero_()
    belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1), grid_size=4)
    still = TensorDictModule(lambda s: 0 * s[..., :1], ["observation"], ["action"])
    return model, belief, still


def collect(parts, num_tasks=100, horizon=HORIZON, **kwargs):
    model, belief, policy = parts
    family = ViscousPendulum()
    family.horizon = horizon
    loc = torch.zeros(num_tasks, 1)
    kwargs = {"num_transitions": 200, "gamma": GAMMA, "seed": 0, **kwargs}
    return collect_simulated_occupancy(
        LearnedBAMDP(family, model, loc, loc, belief), policy, **kwargs
    )


def summary(data) -> tuple[float, float, float, float]:
    """Mean step index and early share, each with its standard error over the (independent)
    tasks."""
    steps = data["step_count"].squeeze(-1).double()
    mean, early = steps.mean(-1), (steps < EARLY).double().mean(-1)
    n = steps.shape[0] ** 0.5
    return float(mean.mean()), float(mean.std() / n), float(early.mean()), float(early.std() / n)


def test_episodes_scheme_samples_the_truncated_discounted_occupancy(parts):
    data = collect(parts, scheme="episodes")
    assert data.batch_size == (100, 200)
    assert int(data["step_count"].max()) == HORIZON - 1  # cut at the horizon
    mean, mean_se, early, early_se = summary(data)
    target_mean, target_early = occupancy_stats(GAMMA, HORIZON)
    assert abs(mean - target_mean) < 4 * mean_se, (mean, mean_se)
    assert abs(early - target_early) < 4 * early_se, (early, early_se)


@pytest.mark.parametrize("envs_per_task", [2, 16])
def test_episodes_scheme_is_unbiased_for_any_parallelism(parts, envs_per_task):
    """Short episodes (γ = 0.8, horizon 20): ~20 episodes per task, a tight check."""
    data = collect(
        parts,
        horizon=20,
        gamma=0.8,
        num_transitions=100,
        scheme="episodes",
        envs_per_task=envs_per_task,
    )
    mean, mean_se, _, _ = summary(data)
    assert abs(mean - occupancy_stats(0.8, 20)[0]) < 4 * mean_se, (mean, mean_se)
    assert mean_se < 0.1  # the window scheme would be 0.75 steps low here


def test_window_scheme_is_biased_towards_early_steps(parts):
    data = collect(parts, scheme="window")
    mean, mean_se, early, early_se = summary(data)
    window_mean, window_early = window_stats(GAMMA, HORIZON)
    assert abs(mean - window_mean) < 4 * mean_se and abs(early - window_early) < 4 * early_se
    target_mean, target_early = occupancy_stats(GAMMA, HORIZON)
    assert target_mean - mean > 6 * mean_se and early - target_early > 4 * early_se


def test_episodes_scheme_is_seeded_and_checks_its_arguments(parts):
    kwargs = {"num_tasks": 2, "horizon": 10, "num_transitions": 20, "scheme": "episodes"}
    a, b = collect(parts, seed=1, **kwargs), collect(parts, seed=1, **kwargs)
    assert (a == b).all() and not (a == collect(parts, seed=2, **kwargs)).all()
    with pytest.raises(ValueError, match="scheme='bogus'"):
        collect(parts, num_tasks=2, scheme="bogus")
    with pytest.raises(ValueError, match="envs_per_task"):
        collect(parts, num_tasks=2, scheme="window", envs_per_task=2)
    with pytest.raises(ValueError, match="envs_per_task=0"):
        collect(parts, num_tasks=2, scheme="episodes", envs_per_task=0)
