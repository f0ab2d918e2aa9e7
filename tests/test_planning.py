import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import SACLoss, ValueEstimators
from torchrl.record.loggers import CSVLogger

from iwvi.planning import (
    FusedSACGradients,
    SACBatch,
    SACConfig,
    SACPlanner,
    action_bounds,
    make_sac_modules,
    native_bf16,
)
from iwvi.tasks import CartpoleSwingUp, TaskFamilyEnv, ViscousPendulum

TINY = {"hidden": (32, 32), "batch_size": 32}

BELIEF_KEYS = ["observation", ("belief", "loc"), ("belief", "log_var")]


def reference_loss(specs, obs_keys, hidden=(256, 256), angle_dims=(), actor_std="softplus"):
    torch.manual_seed(0)
    nets = make_sac_modules(specs, obs_keys, hidden, angle_dims=angle_dims, actor_std=actor_std)
    loss = SACLoss(
        nets.actor,
        nets.qvalue,
        num_qvalue_nets=2,
        loss_function="l2",
        alpha_init=0.2,
        fixed_alpha=True,
        action_spec=specs[1],
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.99)
    loss.features = nets.features
    return loss


def fused_of(loss, specs, bf16=False, actor_std="softplus", compile=False):
    bounds = action_bounds(specs[1])
    return FusedSACGradients.from_sac_loss(loss, *bounds, 0.99, bf16, actor_std, compile)


def random_batch(specs, obs_keys, n=256, seed=1):
    """Transitions with actions inside the bounds, some terminated and some truncated rows."""
    observation_spec, action_spec = specs
    g = torch.Generator().manual_seed(seed)
    low, high = action_spec.space.low, action_spec.space.high

    def obs():
        return {
            key: 2 * torch.randn(n, observation_spec[key].shape[-1], generator=g)
            for key in obs_keys
        }

    terminated = torch.rand(n, 1, generator=g) < 0.2
    truncated = torch.rand(n, 1, generator=g) < 0.2
    nxt = TensorDict(obs(), batch_size=[n])
    nxt["reward"] = -torch.rand(n, 1, generator=g)
    nxt["terminated"], nxt["done"] = terminated, terminated | truncated
    td = TensorDict(obs(), batch_size=[n])
    td["action"] = low + (high - low) * torch.rand(n, action_spec.shape[-1], generator=g)
    td["next"] = nxt
    return td


PENDULUM_SPECS = (
    Composite(observation=Unbounded(shape=(2,))),
    Bounded(-2.0, 2.0, shape=(1,)),
)
BELIEF_SPECS = (
    Composite(
        observation=Unbounded(shape=(4,)),
        belief=Composite(loc=Unbounded(shape=(2,)), log_var=Unbounded(shape=(2,))),
    ),
    Bounded(torch.tensor([-1.0, 0.0]), torch.tensor([3.0, 10.0]), shape=(2,)),
)


@pytest.mark.parametrize(
    ("specs", "obs_keys", "angle_dims", "actor_std"),
    [
        (PENDULUM_SPECS, ["observation"], (), "softplus"),
        (BELIEF_SPECS, BELIEF_KEYS, (), "softplus"),
        (BELIEF_SPECS, BELIEF_KEYS, (1, 3), "softplus"),
        (BELIEF_SPECS, BELIEF_KEYS, (), "exp_clamp"),
    ],
    ids=["pendulum", "belief-2d-action", "belief-angle-features", "authors-std"],
)
def test_fused_gradients_equal_sacloss(specs, obs_keys, angle_dims, actor_std):
    loss = reference_loss(specs, obs_keys, angle_dims=angle_dims, actor_std=actor_std)
    td = random_batch(specs, obs_keys)
    n, k = td.shape[0], specs[1].shape[-1]
    params = [p for p in loss.parameters() if p.requires_grad]

    torch.manual_seed(5)
    out = loss(td.clone())
    (out["loss_actor"] + out["loss_qvalue"]).backward()
    expected = [p.grad.clone() for p in params]
    for p in params:
        p.grad = None

    # SACLoss draws the target's noise first, then the actor loss's: replay both draws.
    torch.manual_seed(5)
    noise = torch.stack([torch.empty(n, k).normal_() for _ in range(2)])
    fused = fused_of(loss, specs, actor_std=actor_std)
    batch = SACBatch.from_tensordict(td, obs_keys)
    if loss.features is not None:  # the fused path reads the features the networks see
        batch = batch._replace(obs=loss.features(batch.obs), next_obs=loss.features(batch.next_obs))
    losses = fused(batch, noise)

    for key in ("loss_actor", "loss_qvalue"):
        torch.testing.assert_close(losses[key], out[key], rtol=1e-5, atol=1e-6)
    assert [id(p) for p in fused.parameters] == [id(p) for p in params]
    for p, ref in zip(params, expected, strict=True):
        rel = (p.grad - ref).norm() / ref.norm().clamp_min(1e-12)
        assert rel < 1e-5, rel


def test_fused_contract_is_the_tensors_passed_in():
    """The scale constants are the actor's mapping; bad inputs are refused by name."""
    from tensordict.nn import NormalParamExtractor
    from torchrl.modules import MLP, ValueOperator

    from iwvi.planning.modules import SCALE_LB, SCALE_MAPPING, SCALE_MIN, SCALE_SHIFT

    raw = torch.linspace(-30, 5, 50)
    extractor = NormalParamExtractor(scale_mapping=SCALE_MAPPING, scale_lb=SCALE_LB)
    _, scale = extractor(torch.stack([torch.zeros(50), raw], -1))
    expected = (torch.nn.functional.softplus(raw + SCALE_SHIFT) + SCALE_MIN).clamp_min(SCALE_LB)
    torch.testing.assert_close(scale.squeeze(-1), expected, rtol=0, atol=0)

    loss = reference_loss(PENDULUM_SPECS, ["observation"], hidden=(8,))
    value = ValueOperator(MLP(in_features=2, out_features=1, num_cells=[8]), ["observation"])
    with_value = SACLoss(
        make_sac_modules(PENDULUM_SPECS, hidden=(8,)).actor,
        make_sac_modules(PENDULUM_SPECS, hidden=(8,)).qvalue,
        value_network=value,
        fixed_alpha=True,
        loss_function="l2",
        action_spec=PENDULUM_SPECS[1],
    )
    with pytest.raises(ValueError, match="value_network=None"):
        fused_of(with_value, PENDULUM_SPECS)
    params = fused_of(loss, PENDULUM_SPECS).parameters
    layers = list(zip(params[::2], params[1::2], strict=True))
    actor, critic = layers[:2], layers[2:]
    with pytest.raises(ValueError, match="critic_layers"):
        FusedSACGradients(actor, actor, actor, -2.0, 2.0, 0.0, 0.99)
    fused = FusedSACGradients(
        actor, critic, critic, torch.tensor([-2.0]), torch.tensor([2.0]), 0.0, 0.9
    )
    batch = SACBatch.from_tensordict(
        random_batch(PENDULUM_SPECS, ["observation"], 16), ["observation"]
    )
    assert set(fused(batch)) == {"loss_actor", "loss_qvalue"}


def test_bf16_losses_close_to_fp32():
    loss = reference_loss(PENDULUM_SPECS, ["observation"])
    batch = SACBatch.from_tensordict(random_batch(PENDULUM_SPECS, ["observation"]), ["observation"])
    noise = torch.randn(2, batch.obs.shape[0], 1)
    fused = fused_of(loss, PENDULUM_SPECS)
    ref = fused(batch, noise)
    ref_grads = [p.grad for p in fused.parameters]
    low = fused_of(loss, PENDULUM_SPECS, bf16=True)(batch, noise)
    for key in ref:
        torch.testing.assert_close(low[key], ref[key], rtol=1e-2, atol=1e-3)
    for p, g in zip(fused.parameters, ref_grads, strict=True):
        assert torch.nn.functional.cosine_similarity(p.grad.flatten(), g.flatten(), 0) > 0.99


def test_terminated_rows_do_not_bootstrap():
    loss = reference_loss(PENDULUM_SPECS, ["observation"], hidden=(16, 16))
    td = random_batch(PENDULUM_SPECS, ["observation"], n=64)
    fused = fused_of(loss, PENDULUM_SPECS)
    batch = SACBatch.from_tensordict(td, ["observation"])
    terminal = fused(batch._replace(terminated=torch.ones_like(batch.terminated)))
    # with every row terminated, the target is the reward whatever the next state is
    moved = batch._replace(terminated=torch.ones_like(batch.terminated), next_obs=batch.obs + 5)
    torch.manual_seed(0)
    a = fused(moved)["loss_qvalue"]
    torch.manual_seed(0)
    b = fused(batch._replace(terminated=torch.ones_like(batch.terminated)))["loss_qvalue"]
    torch.testing.assert_close(a, b)
    torch.manual_seed(0)
    bootstrapped = fused(batch._replace(terminated=torch.zeros_like(batch.terminated)))
    assert not torch.allclose(terminal["loss_qvalue"], bootstrapped["loss_qvalue"])


@pytest.mark.parametrize("family", [ViscousPendulum(), CartpoleSwingUp()], ids=lambda f: f.name)
@pytest.mark.parametrize(
    ("update", "bf16"), [("fused", True), ("fused", False), ("sacloss", False)], ids=str
)
def test_planner_smoke(family, update, bf16):
    env = TaskFamilyEnv(family, batch_size=[4])
    cfg = SACConfig(**TINY, warmup_transitions=64, total_transitions=256, update=update, bf16=bf16)
    planner = SACPlanner(env, cfg)
    stats = planner.train(progress=False)
    assert stats["transitions"] == 256 and planner.updates == 256 - 64
    assert len(planner.replay_buffer) == 256
    assert math.isfinite(stats["loss_actor"]) and math.isfinite(stats["loss_qvalue"])


def test_bf16_default_follows_the_hardware(monkeypatch):
    env = TaskFamilyEnv(ViscousPendulum(), batch_size=[2])
    for native in (True, False):
        monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda n=native: n)
        monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False)
        assert native_bf16("cpu") is native
        assert SACPlanner(env, SACConfig(**TINY)).bf16 is native  # bf16=None: the hardware's
    assert SACPlanner(env, SACConfig(**TINY, bf16=True)).bf16 is True  # an explicit choice wins
    assert SACPlanner(env, SACConfig(**TINY, bf16=True, update="sacloss")).bf16 is False


def test_truncation_is_stored_as_done_not_terminated(tmp_path):
    env = TaskFamilyEnv(ViscousPendulum(), batch_size=[2])
    logger = CSVLogger("sac", log_dir=str(tmp_path))
    cfg = SACConfig(**TINY, warmup_transitions=402, total_transitions=402, log_interval=100)
    planner = SACPlanner(env, cfg, logger=logger)
    stats = planner.train(progress=False)  # 201 steps: one horizon (200) per env
    data = planner.replay_buffer[:]
    assert int(data["next", "done"].sum()) == 2
    assert not data["next", "terminated"].any()
    assert -200 <= stats["episode_return"] <= 0
    logged = {p.stem for p in tmp_path.rglob("*.csv")}
    assert {"reward", "episode_return", "updates"} <= logged


class CountdownEnv(EnvBase):
    """Observation: steps since reset; reward 1 per step; sub-env ``i`` ends after ``i + 1``."""

    def __init__(self, batch: int) -> None:
        super().__init__(batch_size=torch.Size([batch]))
        self.observation_spec = Composite(observation=Unbounded(shape=(batch, 1)), shape=[batch])
        self.action_spec = Bounded(-1.0, 1.0, shape=(batch, 1))
        self.reward_spec = Unbounded(shape=(batch, 1))
        flag = Categorical(2, shape=(batch, 1), dtype=torch.bool)
        self.full_done_spec = Composite(
            done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=[batch]
        )
        self.length = torch.arange(1, batch + 1).unsqueeze(-1)

    def _set_seed(self, seed):
        pass

    def _reset(self, tensordict=None, **kwargs):
        zeros = torch.zeros(self.batch_size[0], 1, dtype=torch.bool)
        return TensorDict(
            observation=torch.zeros(self.batch_size[0], 1),
            done=zeros,
            terminated=zeros.clone(),
            truncated=zeros.clone(),
            batch_size=self.batch_size,
        )

    def _step(self, tensordict):
        t = tensordict["observation"] + 1
        end = t >= self.length
        return TensorDict(
            observation=t,
            reward=torch.ones_like(t),
            done=end,
            terminated=end.clone(),
            truncated=torch.zeros_like(end),
            batch_size=self.batch_size,
        )


def test_partial_resets_keep_running_envs():
    """Only the envs whose episode ended are reset; the others carry on; the returns of
    episodes of different lengths are averaged over the episodes that ended."""
    cfg = SACConfig(**TINY, warmup_transitions=36, total_transitions=36)
    planner = SACPlanner(CountdownEnv(3), cfg)
    stats = planner.train(progress=False)  # 12 steps: 12 + 6 + 4 episodes of 1, 2, 3 steps
    obs = planner.replay_buffer[:]["observation"].reshape(12, 3)
    assert obs[:, 0].tolist() == [0.0] * 12
    assert obs[:, 1].tolist() == [0.0, 1.0] * 6
    assert obs[:, 2].tolist() == [0.0, 1.0, 2.0] * 4
    assert stats["episode_return"] == pytest.approx((12 * 1 + 6 * 2 + 4 * 3) / 22)


def test_warm_start_copies_actor_and_critics():
    env = TaskFamilyEnv(ViscousPendulum(), batch_size=[2])
    cfg = SACConfig(**TINY, warmup_transitions=32, total_transitions=64)
    first = SACPlanner(env, cfg)
    first.train(progress=False)
    second_cfg = SACConfig(**TINY, warmup_transitions=0)
    second = SACPlanner(env, second_cfg, init_state=first.policy_state(), seed=1)
    third = SACPlanner(env, SACConfig(**TINY), seed=1)
    third.warm_start(first.policy_state(), mode="warm")
    for planner in (second, third):
        for key, value in first.policy_state().items():
            torch.testing.assert_close(planner.policy_state()[key], value, rtol=0, atol=0)
    obs = env.reset()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        torch.testing.assert_close(
            second.policy(obs.clone())["action"], first.policy(obs)["action"]
        )
    # the fused update keeps training the (in place) loaded parameters
    second.train(64, progress=False)
    key = next(k for k in first.policy_state() if k.startswith("actor_network_params"))
    assert not torch.equal(second.policy_state()[key], first.policy_state()[key])


def test_checkpoint_round_trip():
    env = TaskFamilyEnv(ViscousPendulum(), batch_size=[2])
    cfg = SACConfig(**TINY, warmup_transitions=32, total_transitions=64)
    planner = SACPlanner(env, cfg)
    planner.train(progress=False)
    restored = SACPlanner(env, SACConfig(**TINY), seed=3)
    restored.load_state_dict(planner.state_dict())
    assert (restored.transitions, restored.updates) == (64, 32)
    for (name, a), b in zip(
        planner.loss_module.state_dict().items(),
        restored.loss_module.state_dict().values(),
        strict=True,
    ):
        torch.testing.assert_close(a, b, rtol=0, atol=0, msg=name)
    state = restored.optimizer.state_dict()["state"]
    assert len(state) == len(planner.optimizer.state_dict()["state"]) > 0
    planner.load_state_dict(restored.state_dict())  # a running collection restarts
    assert planner.train(8, progress=False)["transitions"] == 72


def test_deterministic_policy_is_repeatable():
    env = TaskFamilyEnv(CartpoleSwingUp(), batch_size=[5])
    planner = SACPlanner(env, SACConfig(**TINY))
    obs = env.reset()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a = planner.policy(obs.clone())["action"]
        b = planner.policy(obs.clone())["action"]
        rollout = env.rollout(3, planner.policy)
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert rollout.shape == (5, 3)
    low, high = env.action_spec.space.low, env.action_spec.space.high
    assert ((a >= low) & (a <= high)).all()
    with set_exploration_type(ExplorationType.RANDOM):
        assert not torch.equal(planner.policy(obs.clone())["action"], a)


@pytest.mark.parametrize("bf16", [False, True])
def test_same_seed_same_parameters(bf16):
    def run(seed):
        env = TaskFamilyEnv(ViscousPendulum(), batch_size=[2])
        cfg = SACConfig(**TINY, warmup_transitions=32, total_transitions=80, bf16=bf16)
        planner = SACPlanner(env, cfg, seed=seed)
        planner.train(progress=False)
        return planner.policy_state()

    a, b, c = run(0), run(0), run(1)
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    assert any(not torch.equal(a[key], c[key]) for key in a)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("batch_size", 0),
        ("tau", 0.0),
        ("alpha", -0.2),
        ("utd_ratio", 0),
        ("warmup_transitions", -1),
        ("total_transitions", 0),
        ("buffer_size", 8),
        ("update", "adam"),
        ("hidden", ()),
    ],
)
def test_bad_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=f"{field}="):
        SACConfig(**{field: value})


def test_bad_config_combinations():
    env = TaskFamilyEnv(ViscousPendulum(), batch_size=[2])
    with pytest.raises(ValueError, match="num_envs"):
        SACPlanner(env, SACConfig(num_envs=3))
    with pytest.raises(ValueError, match="batch_size"):
        SACPlanner(TaskFamilyEnv(ViscousPendulum(), batch_size=[2, 2]), SACConfig())
    with pytest.raises(ValueError, match="obs_keys"):
        make_sac_modules(env, [])


def evaluate(policy, family, tasks=16, seed=123):
    """Mean undiscounted 200-step return of the deterministic policy on fresh tasks."""
    env = TaskFamilyEnv(family, batch_size=[tasks])
    env.set_seed(seed)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        rollout = env.rollout(family.horizon, policy)
    return rollout["next", "reward"].sum(-2).mean().item()


@pytest.mark.slow
def test_sac_learns_pendulum_swing_up():
    family = ViscousPendulum()
    env = TaskFamilyEnv(family, batch_size=[4])
    cfg = SACConfig(hidden=(64, 64), warmup_transitions=1_000, total_transitions=12_000)
    planner = SACPlanner(env, cfg)
    before = evaluate(planner.policy, family)
    planner.train(progress=False)
    after = evaluate(planner.policy, family)
    assert after > before + 40, (before, after)


def test_critic_first_computes_the_actor_loss_with_the_stepped_critics():
    """The authors' order: the critics' gradients and Adam step come first; the actor's loss
    and gradients are then those of the updated critics (same noise), not the old ones."""
    specs, keys = BELIEF_SPECS, BELIEF_KEYS
    td = random_batch(specs, keys, n=64)
    n, k = td.shape[0], specs[1].shape[-1]
    noise = torch.randn(2, n, k, generator=torch.Generator().manual_seed(3))
    batch = SACBatch.from_tensordict(td, keys)

    def setup():
        loss = reference_loss(specs, keys, hidden=(32, 32))
        optimizer = torch.optim.Adam(loss.parameters(), lr=1e-2)
        return loss, optimizer, fused_of(loss, specs)

    _, optimizer, fused = setup()
    out = fused(batch, noise, between=optimizer.step)  # critics step, actor grads after
    actor_first_order = [p.grad.clone() for p in fused.actor_parameters]

    _, optimizer_b, fused_b = setup()  # the same, by hand: critic step, then the actor
    reference = fused_b(batch, noise)
    for p in fused_b.actor_parameters:
        p.grad = None
    optimizer_b.step()  # the critics alone
    assert torch.equal(out["loss_qvalue"], reference["loss_qvalue"])
    again = fused_b(batch, noise)  # the actor's loss with the stepped critics
    for got, want in zip(actor_first_order, fused_b.actor_parameters, strict=True):
        torch.testing.assert_close(got, want.grad, rtol=0, atol=0)
    assert torch.equal(out["loss_actor"], again["loss_actor"])
    assert not torch.equal(out["loss_actor"], reference["loss_actor"])  # the order matters


@pytest.mark.slow
@pytest.mark.parametrize("order", ["joint", "critic_first"])
def test_compiled_pass_gives_the_eager_gradients(order):
    """``compile=True`` runs the same pass through inductor: losses and every gradient equal
    the eager pass's to float32 rounding, in both update orders, and the parameters it
    writes are the networks' own."""
    specs, keys = BELIEF_SPECS, BELIEF_KEYS
    batch = SACBatch.from_tensordict(random_batch(specs, keys, n=64), keys)
    noise = torch.randn(2, 64, specs[1].shape[-1], generator=torch.Generator().manual_seed(4))
    results = []
    for compile in (False, True):
        torch.manual_seed(0)
        loss = reference_loss(specs, keys, hidden=(32, 32))
        optimizer = torch.optim.Adam(loss.parameters(), lr=1e-2)
        fused = fused_of(loss, specs, compile=compile)
        assert fused.compiled is compile
        params = [p for p in loss.parameters() if p.requires_grad]
        assert [id(p) for p in fused.parameters] == [id(p) for p in params]
        between = optimizer.step if order == "critic_first" else None
        # two calls (with critic_first the second sees stepped critics): the compiled code reruns
        losses = [fused(batch, noise, between=between) for _ in range(2)]
        results.append((losses[-1], [p.grad.clone() for p in fused.parameters]))
    (eager_losses, eager_grads), (losses, grads) = results
    for key in ("loss_actor", "loss_qvalue"):
        torch.testing.assert_close(losses[key], eager_losses[key], rtol=1e-5, atol=1e-6)
    for got, want in zip(grads, eager_grads, strict=True):
        torch.testing.assert_close(got, want, rtol=1e-4, atol=1e-6)
