"""TD3+BC's behaviour term on the real rows of SAC's batch (``sac.bc_alpha``)."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from iwvi.config import SACConfig
from iwvi.planning import SACBatch
from iwvi.planning.update import SACUpdate
from iwvi.tasks import TaskFamilyEnv, ViscousPendulum


def transitions(n: int, seed: int) -> TensorDict:
    generator = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, 2, generator=generator)
    return TensorDict(
        observation=obs,
        action=1.5 * obs[:, :1].tanh(),  # a behaviour the actor can learn
        next=TensorDict(
            observation=obs + 0.1,
            reward=torch.randn(n, 1, generator=generator),
            done=torch.zeros(n, 1, dtype=torch.bool),
            terminated=torch.zeros(n, 1, dtype=torch.bool),
        ),
        batch_size=[n],
    )


def build(bc_alpha, update="fused", seed=0):
    torch.manual_seed(seed)
    env = TaskFamilyEnv(ViscousPendulum(), batch_size=[2])
    config = SACConfig(
        hidden=(16,), batch_size=32, real_ratio=0.5, bc_alpha=bc_alpha, update=update, bf16=False
    )
    return SACUpdate.build(env, config, ["observation"], None, 0.99)


def replay() -> TensorDictReplayBuffer:
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(64))
    buffer.extend(transitions(64, seed=1))
    return buffer


@pytest.mark.parametrize("update", ["fused", "sacloss"])
def test_the_behaviour_gradient_is_the_scaled_squared_error_of_the_mean_action(update):
    learner = build(bc_alpha=2.5, update=update)
    real = transitions(16, seed=2)
    learner.optimizer.zero_grad(set_to_none=True)
    error = learner.behaviour_grads(real)
    got = [p.grad.clone() for p in learner.actor_parameters]
    # the reference, written out: mid + half · tanh(loc), Q of the first critic
    loss = learner.loss_module
    head = loss.actor_network[0]
    loc = head(real.select("observation").clone())["loc"]
    mean_action = 2.0 * loc.tanh()  # the pendulum's torque bounds are ±2
    reference = (mean_action - real["action"]).square().sum(-1).mean()
    with torch.no_grad(), loss.qvalue_network_params[0].to_module(loss.qvalue_network):
        q = loss.qvalue_network(real.clone())["state_action_value"]
    expected = torch.autograd.grad(q.abs().mean() / 2.5 * reference, learner.actor_parameters)
    assert error == pytest.approx(float(reference.detach()), rel=1e-6)
    for g, e in zip(got, expected, strict=True):
        torch.testing.assert_close(g, e)


def test_the_fused_behaviour_term_matches_its_autograd_reference():
    batch = transitions(32, seed=4)
    noise = torch.randn(2, 32, 1, generator=torch.Generator().manual_seed(5))
    with_term, plain = build(bc_alpha=2.5), build(bc_alpha=None)
    assert with_term.fused.bc_rows == 16 and plain.fused.bc_rows == 0
    fused_batch = SACBatch.from_tensordict(batch, ["observation"])
    losses = with_term.fused(fused_batch, noise)
    plain_losses = plain.fused(fused_batch, noise)
    plain.bc_alpha = 2.5
    error = plain.behaviour_grads(batch[:16])  # adds the term's gradients to SAC's
    assert float(losses["loss_bc"]) == pytest.approx(float(error), rel=1e-5)
    assert float(losses["loss_actor"]) == pytest.approx(float(plain_losses["loss_actor"]))
    for p, q in zip(with_term.fused.parameters, plain.fused.parameters, strict=True):
        torch.testing.assert_close(p.grad, q.grad, rtol=1e-5, atol=1e-6)


def test_the_behaviour_term_pulls_the_policy_to_the_real_actions():
    def error_after(bc_alpha):
        learner = build(bc_alpha=bc_alpha)
        real = transitions(64, seed=2)
        torch.manual_seed(3)
        learner(replay(), 600, real=real, real_batch=16)
        learner.optimizer.zero_grad(set_to_none=True)
        return float(learner.behaviour_grads(real))

    plain = build(bc_alpha=None)
    real = transitions(64, seed=2)
    torch.manual_seed(3)
    losses = plain(replay(), 600, real=real, real_batch=16)
    assert "loss_bc" not in losses
    plain.bc_alpha = 1.0  # measure the error of the policy SAC alone trained
    plain.optimizer.zero_grad(set_to_none=True)
    sac_alone = float(plain.behaviour_grads(real))
    assert error_after(0.01) < 0.5 * sac_alone


def test_the_update_reports_the_behaviour_loss_and_needs_real_rows():
    learner = build(bc_alpha=2.5)
    losses = learner(replay(), 3, real=transitions(16, seed=2), real_batch=16)
    assert set(losses) == {"loss_actor", "loss_qvalue", "loss_bc"}
    assert torch.isfinite(losses["loss_bc"])
    with pytest.raises(ValueError, match="bc_alpha needs real transitions"):
        learner(replay(), 1)


def test_a_behaviour_term_without_real_rows_is_a_named_error():
    with pytest.raises(ValueError, match="bc_alpha"):
        SACConfig(bc_alpha=2.5)  # real_ratio 0: no real rows
    with pytest.raises(ValueError, match="bc_alpha"):
        SACConfig(real_ratio=0.5, bc_alpha=0.0)
