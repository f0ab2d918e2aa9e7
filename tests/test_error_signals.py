"""Candidate error signals scored where a planned policy goes (iwvi.evaluation.error_signals)."""

import itertools

import pytest
import torch
from torchrl.envs.utils import RandomPolicy

from iwvi.data import collect_offline_dataset
from iwvi.envs.bamdp import LearnedBAMDP, SimulatedReward
from iwvi.evaluation import (
    auroc,
    ensemble_nll,
    error_signals,
    fit_decoder_ensemble,
    planned_penalty_check,
    signal_summary,
)
from iwvi.evaluation.error_signals import decoder_sigma, disagreement
from iwvi.models import BAMDPModel
from iwvi.models.belief import GridBelief
from iwvi.models.conditioned import DensityRatioModel, PenaltyModel
from iwvi.tasks import TaskFamilyEnv, ViscousPendulum


@pytest.fixture(scope="module")
def fitted():
    family = ViscousPendulum()
    data = collect_offline_dataset(family, num_tasks=4, num_transitions=50, seed=3)
    model = BAMDPModel(2, 1)
    model.fit_normalization(data)
    loc = torch.linspace(-1, 1, 4).unsqueeze(-1)
    members = fit_decoder_ensemble(model, data, loc, members=3, steps=800, seed=5)
    return family, data, model, loc, members


def brute_force_auroc(score, positive):
    pos, neg = score[positive], score[~positive]
    wins = [float(p > n) + 0.5 * float(p == n) for p, n in itertools.product(pos, neg)]
    return sum(wins) / len(wins)


def test_auroc_is_the_pairwise_win_rate_with_ties_half():
    generator = torch.Generator().manual_seed(0)
    score = torch.randint(0, 6, (40,), generator=generator).float()  # many ties
    positive = torch.rand(40, generator=generator) < 0.3
    assert auroc(score, positive) == pytest.approx(brute_force_auroc(score, positive))
    assert auroc(score, ~positive) == pytest.approx(1 - auroc(score, positive))
    assert torch.isnan(torch.tensor(auroc(score, torch.zeros(40, dtype=torch.bool))))


def test_ensemble_is_seeded_fits_the_data_and_leaves_the_global_stream(fitted):
    _, data, model, loc, members = fitted
    before = torch.random.get_rng_state()
    again = fit_decoder_ensemble(model, data, loc, members=3, steps=800, seed=5)
    assert torch.equal(torch.random.get_rng_state(), before)
    pairs = data.select("observation", "action")
    torch.testing.assert_close(disagreement(again, pairs, loc), disagreement(members, pairs, loc))
    # the members start from their own initialisations and fit far better than the untrained decoder
    assert (disagreement(members, pairs, loc) > 0).all()
    untrained = ensemble_nll([model.decoder], data, loc)
    assert (ensemble_nll(members, data, loc) < untrained - 1.0).all()


def test_disagreement_grows_away_from_the_data(fitted):
    _, data, _, loc, members = fitted
    pairs = data.select("observation", "action")
    far = pairs.clone()
    far["observation"] = far["observation"] * 20 + 30
    near, away = disagreement(members, pairs, loc), disagreement(members, far, loc)
    assert away.median() > 10 * near.median()


def test_signals_at_each_place_and_their_scores(fitted):
    family, data, model, loc, members = fitted
    log_var = torch.zeros_like(loc)
    belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1))
    bamdp = LearnedBAMDP(family, model, loc, log_var, belief)
    policy = RandomPolicy(TaskFamilyEnv(family, batch_size=[4]).action_spec)
    penalty, ratio = PenaltyModel(2, 1, 1), DensityRatioModel(2, 1, 1)
    reward = SimulatedReward(penalty, coef=0.01)
    check = planned_penalty_check(bamdp, reward, -5.0, data["task_params"][:, 0], policy, data)
    signals = error_signals(check, model, loc, log_var, members, ratio)
    assert set(signals) == {"u_hat", "decoder_sigma", "ensemble_disagreement", "log_ratio"}
    simulated = check.pairs["simulated"]
    assert signals["log_ratio"]["simulated"].shape == (4, family.horizon)
    torch.testing.assert_close(
        signals["decoder_sigma"]["simulated"], decoder_sigma(model, simulated, loc)
    )
    # û at the pairs is the check's own û (minus h̃_min there)
    torch.testing.assert_close(signals["u_hat"]["offline"] + 5.0, check.u["offline"])
    assert set(error_signals(check, model, loc, log_var)) == {"u_hat", "decoder_sigma"}


def test_the_true_error_is_the_perfect_signal_and_its_negation_the_worst():
    generator = torch.Generator().manual_seed(1)
    offline = torch.randn(4, 50, generator=generator)
    simulated = torch.randn(4, 20, generator=generator) * 3 + 1  # some above the offline p99
    nll = {"offline": offline, "simulated": simulated}
    candidates = {"truth": nll, "negated": {k: -v for k, v in nll.items()}}
    scores = signal_summary(candidates, nll)
    assert scores["truth/spearman"] == pytest.approx(1.0)
    assert scores["negated/spearman"] == pytest.approx(-1.0)
    assert scores["truth/auroc"] == 1.0 and scores["negated/auroc"] == 0.0
    rise = (simulated.mean() - offline.mean()) / offline.std()
    assert scores["truth/rise"] == scores["nll/rise"] == pytest.approx(float(rise))
