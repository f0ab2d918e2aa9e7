import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from iwvi.data import collect_offline_dataset
from iwvi.envs import LearnedBAMDP, SimulatedReward, SimulationBAMDPEnv, offline_state_bound
from iwvi.envs.stopping import GeometricStopping
from iwvi.models import BAMDPModel
from iwvi.models.belief import GridBelief
from iwvi.tasks import CartpoleSwingUp, ViscousPendulum


def make_env(batch, family=None, state_bound=None, **kwargs):
    family = family or ViscousPendulum()
    torch.manual_seed(0)
    z_dim = 1 if family.state_dim == 2 else 2
    model = BAMDPModel(family.state_dim, family.action_dim)
    if z_dim == 2:
        from iwvi.models import ModelConfig

        model = BAMDPModel(family.state_dim, family.action_dim, ModelConfig(z_dim=2))
    loc = torch.linspace(-1, 1, 5).unsqueeze(-1).expand(5, z_dim).clone()
    log_var = torch.full((5, z_dim), -4.0)
    belief = GridBelief(model.decoder, torch.zeros(z_dim), torch.zeros(z_dim))
    bamdp = LearnedBAMDP(family, model, loc, log_var, belief, state_bound)
    return SimulationBAMDPEnv(bamdp, batch_size=[batch], **kwargs)


@pytest.mark.parametrize("batch", [1, 256])
def test_check_env_specs(batch):
    env = make_env(batch)
    env.set_seed(0)
    check_env_specs(env)


def test_check_env_specs_cartpole():
    env = make_env(8, CartpoleSwingUp())
    check_env_specs(env)


def test_reset_draws_tasks_and_latents():
    env = make_env(2000)
    env.set_seed(1)
    td = env.reset()
    counts = torch.bincount(td["task_index"], minlength=5)
    assert (counts > 300).all()  # uniform over the 5 tasks
    noise = td["z"] - env.task_loc[td["task_index"]]
    assert abs(noise.std().item() - torch.tensor(-2.0).exp().item()) < 0.01  # σ = e^{-4/2}
    torch.testing.assert_close(td["belief", "loc"], env.belief.init_state(2000)["loc"])
    fixed = make_env(10, sample_z=False, task_assignment=torch.arange(10) % 5).reset()
    assert (fixed["task_index"] == torch.arange(10) % 5).all()
    torch.testing.assert_close(fixed["z"], fixed["task_loc"])


class ConstantPenalty(torch.nn.Module):
    def forward(self, obs):
        return torch.full((*obs.shape[:-1], 1), 3.0)


def test_penalised_reward_and_horizon():
    penalty = TensorDictModule(ConstantPenalty(), in_keys=["observation"], out_keys=["penalty"])
    bound = torch.tensor([1e3, 1e3])
    plain = make_env(16, state_bound=bound)
    penalised = make_env(16, state_bound=bound, reward=SimulatedReward(penalty, coef=0.5))
    plain.set_seed(0)
    penalised.set_seed(0)
    torch.manual_seed(0)
    a = plain.rollout(250, break_when_any_done=False)
    torch.manual_seed(0)
    b = penalised.rollout(250, break_when_any_done=False)
    diverged = a["next", "terminated"]
    torch.testing.assert_close(b["next", "reward"][~diverged], a["next", "reward"][~diverged] - 1.5)
    done = a["next", "done"].squeeze(-1)
    steps = a["next", "step_count"].squeeze(-1)
    assert (done == ((steps == 200) | diverged.squeeze(-1))).all()
    # the known reward is paid on the pre-step state
    expected = ViscousPendulum().reward(a["observation"], a["action"])
    ok = ~diverged.squeeze(-1)
    torch.testing.assert_close(a["next", "reward"].squeeze(-1)[ok], expected[ok])


def test_non_finite_predictions_count_as_divergence():
    env = make_env(4)
    with torch.no_grad():
        env.model.decoder.out.bias[0] = float("inf")
    rollout = env.rollout(3, break_when_any_done=False)
    assert rollout["next", "terminated"].all()
    assert torch.isfinite(rollout["next", "observation"]).all()


def test_divergence_is_clipped_terminated_and_punished():
    env = make_env(
        64, state_bound=torch.tensor([0.5, 0.5]), reward=SimulatedReward(divergence_reward=-200.0)
    )
    env.set_seed(0)
    rollout = env.rollout(5, break_when_any_done=False)
    term = rollout["next", "terminated"].squeeze(-1)
    assert term.any()
    assert (rollout["next", "observation"].abs() <= 0.5).all()
    assert (rollout["next", "reward"][term] == -200.0).all()
    assert not (rollout["next", "truncated"] & rollout["next", "terminated"]).any()


def test_offline_state_bound():
    data = collect_offline_dataset(ViscousPendulum(), num_tasks=3, num_transitions=20)
    bound = offline_state_bound(data)
    largest = torch.cat((data["observation"], data["next", "observation"]), 1).abs().amax((0, 1))
    torch.testing.assert_close(bound, 2 * largest)


def test_geometric_stopping_gives_discounted_episode_lengths():
    env = TransformedEnv(
        make_env(4000, sample_z=False), GeometricStopping(0.9, torch.Generator().manual_seed(0))
    )
    rollout = env.rollout(3, break_when_any_done=False)
    done_first = rollout["next", "done"][:, 0].float().mean()
    assert abs(done_first.item() - 0.1) < 0.02


def test_bad_arguments():
    model = BAMDPModel(2, 1)
    bamdp = LearnedBAMDP(
        ViscousPendulum(), model, torch.zeros(2, 1), torch.zeros(2, 1), GridBelief(model.decoder)
    )
    with pytest.raises(ValueError, match="one dimension"):
        SimulationBAMDPEnv(bamdp, batch_size=[2, 2])
    with pytest.raises(ValueError, match=r"must both be \[M, z_dim\]"):
        LearnedBAMDP(ViscousPendulum(), model, torch.zeros(2), torch.zeros(2), bamdp.belief)
    with pytest.raises(ValueError, match="divergence_mode='subtract'"):
        SimulatedReward(divergence_mode="subtract")
    with pytest.raises(ValueError, match="task_assignment must index"):
        make_env(3, task_assignment=torch.tensor([0, 1, 7]))
    td = TensorDict(batch_size=[])
    assert td.batch_size == ()
