"""Each choice preset=paper takes from the authors' code is a config field whose code path
differs from preset=default's (docs/deviations.md, "Presets"); test_presets.py checks that
the preset sets every field it lists."""

import math

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from conftest import CONFIG_DIR
from iwvi.config import FitConfig, RunConfig
from iwvi.config.hydra import to_run_config
from iwvi.data import collect_offline_dataset
from iwvi.envs import LearnedBAMDP, collect_simulated_occupancy
from iwvi.models import BAMDPModel
from iwvi.models.belief import GridBelief
from iwvi.objectives.penalty import min_nll, model_nll, transition_nll
from iwvi.planning import make_sac_modules
from iwvi.tasks import CartpoleSwingUp, ViscousPendulum, make_family, upright_reward
from iwvi.trainers import RunContext, make_run_state
from iwvi.trainers.fitting import EarlyStoppedFitter
from iwvi.trainers.phases.base import encode_tasks
from iwvi.trainers.state import BeliefPrior


@pytest.fixture(scope="module")
def paper() -> RunConfig:
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return to_run_config(compose("joint_opt", overrides=["preset=paper", "task=cartpole"]))


def test_the_paper_preset_takes_the_authors_choices(paper):
    default = RunConfig()
    assert (paper.ratio.fit.score_initial, paper.ratio.oversample) == (True, 3)
    assert (paper.ratio.occupancy_envs, paper.ratio.first_start) == (1, "rest")
    assert paper.penalty.model_loss_weighting == "unnormalised"
    assert default.penalty.model_loss_weighting == "per_task"  # eq. 6
    assert (paper.penalty.conditioning, paper.penalty.h_min_z) == ("belief", "sample")
    assert paper.ratio.fit.tasks_per_step == paper.penalty.fit.tasks_per_step == 1
    assert paper.vae_fit.valid_noise == paper.penalty.fit.valid_noise == "fresh"
    sac = paper.sac
    assert (sac.actor_std, sac.init, sac.update_order) == ("exp_clamp", "xavier", "critic_first")
    assert paper.variant == "authors"


class NoisyLoss(torch.nn.Module):
    """A loss whose value is its parameter plus a standard-normal draw."""

    def __init__(self) -> None:
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(()))

    def forward(self, data):
        return TensorDict(loss=self.w.square() + torch.randn(()))


@pytest.mark.parametrize("noise", ["fixed", "fresh"])
def test_fresh_validation_noise_draws_new_numbers_each_epoch(noise):
    loss = NoisyLoss()
    config = FitConfig(lr=1e-12, patience=50, max_epochs=6, valid_noise=noise)
    data = TensorDict(x=torch.zeros(4, 1), batch_size=[4])
    result = EarlyStoppedFitter(loss, loss, config, progress=False).fit(data, data)
    distinct = len(set(result.history["valid_loss"]))
    assert distinct == (1 if noise == "fixed" else 6)


def test_the_first_occupancy_episode_of_each_task_starts_at_rest():
    family, model = ViscousPendulum(), BAMDPModel(2, 1)
    belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1), grid_size=8)
    seen = []

    def still(observation):
        if not seen:
            seen.append(observation.clone())
        return torch.zeros(*observation.shape[:-1], 1)

    policy = TensorDictModule(still, ["observation"], ["action"])
    common = {"num_transitions": 5, "oversample": 3, "scheme": "episodes", "envs_per_task": 2}
    loc = torch.zeros(3, 1)
    for first_start in ("rest", "initial_law"):
        seen.clear()
        bamdp = LearnedBAMDP(family, model, loc, loc, belief)
        collect_simulated_occupancy(bamdp, policy, first_start=first_start, **common)
        first = seen[0]  # sub-env k·M + m runs task m: the first M are each task's first
        at_rest = (first == torch.tensor([math.pi, 0.0])).all(-1)
        expected = [True] * 3 + [False] * 3 if first_start == "rest" else [False] * 6
        assert at_rest.tolist() == expected, first_start


def test_the_three_weightings_of_the_model_loss():
    data = collect_offline_dataset(ViscousPendulum(), num_tasks=2, num_transitions=3)
    model, loc, log_var = BAMDPModel(2, 1), torch.zeros(2, 1), torch.full((2, 1), -30.0)
    nll = transition_nll(model, data, loc)  # σ ≈ 0: every z draw is μ_m
    weight = torch.tensor([[1.0, 1.0, 1.0], [6.0, 0.0, 0.0]])
    got = {
        w: float(model_nll(model, data, loc, log_var, weight, num_samples=1, weighting=w))
        for w in ("per_task", "joint", "unnormalised")
    }
    per_task = (nll[0].mean() + nll[1, 0]) / 2  # each task counts 1/M
    joint = (nll[0].sum() + 6 * nll[1, 0]) / 9  # task 1 counts by its Σₙŵ = 6
    unnormalised = (nll[0].sum() + 6 * nll[1, 0]) / 6
    for key, want in (("per_task", per_task), ("joint", joint), ("unnormalised", unnormalised)):
        assert math.isclose(got[key], float(want), rel_tol=1e-5), key


def small_state(config: RunConfig):
    family = ViscousPendulum()
    data = collect_offline_dataset(family, num_tasks=4, num_transitions=10)
    state = make_run_state(config, family, data)
    return family, state


def test_h_min_at_a_sampled_z_differs_from_h_min_at_the_mean():
    _, state = small_state(RunConfig(progress=False))
    with torch.no_grad():
        state.model.encoder.head[-1].bias[1:] = 2.0  # wide q_m: a draw is far from μ_m
    encode_tasks(state, "mean")
    at_mean = state.h_min
    assert at_mean == float(min_nll(state.model, state.data, state.task_loc))
    encode_tasks(state, "sample", seed=3)
    assert state.h_min != at_mean


def test_the_penalty_reads_the_online_belief_with_conditioning_belief():
    for conditioning, keys in (
        ("task", ["task_loc", "task_log_var"]),
        ("belief", [("belief", "loc"), ("belief", "log_var")]),
    ):
        config = RunConfig(progress=False)
        config.penalty.conditioning = conditioning
        family, state = small_state(config)
        encode_tasks(state)
        state.prior, state.kappa = BeliefPrior(torch.zeros(1), torch.zeros(1)), 1e-3
        env = RunContext(config, family).simulation_env(state, 2)
        assert env.penalty.in_keys[3:] == keys
        assert env.penalty.module is state.penalty.net  # the fitted û, read differently
        env.rollout(3)  # the keys it reads are in the step's tensordict


def test_xavier_init_zeroes_the_biases_and_changes_the_weights():
    specs = (
        ViscousPendulum().action_low,
        ViscousPendulum().action_high,
    )
    from torchrl.data import Bounded, Composite, Unbounded

    obs = Composite(observation=Unbounded(shape=(2,)))
    action = Bounded(specs[0], specs[1], shape=(1,))
    torch.manual_seed(0)
    default = make_sac_modules((obs, action), hidden=(8,))
    torch.manual_seed(0)
    xavier = make_sac_modules((obs, action), hidden=(8,), init="xavier")
    biases = [p for n, p in xavier.actor.named_parameters() if n.endswith("bias")]
    assert biases and all(torch.equal(b, torch.zeros_like(b)) for b in biases)
    w_default = next(p for n, p in default.qvalue.named_parameters() if n.endswith("weight"))
    w_xavier = next(p for n, p in xavier.qvalue.named_parameters() if n.endswith("weight"))
    assert not torch.equal(w_default, w_xavier)


def test_the_authors_cartpole_pays_the_post_step_state_and_draws_their_lengths():
    authors, paper = make_family("cartpole", variant="authors"), make_family("cartpole")
    assert isinstance(authors, CartpoleSwingUp) and authors.reward_state == "post"
    params = authors.sample_params((1000,), torch.Generator().manual_seed(0))
    assert 0.3 <= float(params[:, 1].min()) and float(params[:, 1].max()) < 0.4
    state = paper.sample_initial_state((5,), torch.Generator().manual_seed(1))
    action = torch.full((5, 1), 10.0)
    nxt = authors.step(state, action, params[:5])
    assert torch.equal(authors.transition_reward(state, action, nxt), upright_reward(nxt[..., 2]))
    assert torch.equal(paper.transition_reward(state, action, nxt), upright_reward(state[..., 2]))
    # the initial angle: the reference law's full turn plus N(0, 0.25) noise
    gen = lambda: torch.Generator().manual_seed(2)  # noqa: E731
    ref = make_family("cartpole", variant="ref").sample_initial_state((4000,), gen())
    ours = authors.sample_initial_state((4000,), gen())
    spread = (ours[:, 2] - ref[:, 2]).std()
    assert 0.45 < float(spread) < 0.55  # std 0.5 = √0.25
    assert torch.equal(ours[:, [0, 1, 3]], ref[:, [0, 1, 3]])


def test_the_authors_model_loss_below_h_min_is_a_named_error(tmp_path):
    from conftest import make_trainer, tiny_config

    config = tiny_config(outer=2)
    config.penalty.model_loss_weighting = "unnormalised"
    trainer = make_trainer(config, tmp_path)

    def tiny_weights(state, phase):
        # ŵ ≈ 0 on every offline transition: the next round's ℓ̃ ≈ 0, below the positive
        # h̃_min of a decoder fitted at tiny budgets
        if phase.name == "it2/iw0/ratio":
            state.ratio_weight = torch.full_like(state.ratio_weight, 1e-6)

    trainer.register_op("post_ratio_fit", tiny_weights)
    with pytest.raises(ValueError, match="model_loss_weighting='unnormalised'"):
        trainer.train()
