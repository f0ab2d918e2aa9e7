"""Best-iterate selection by the objective J, warm-start modes, angle features and logging."""

import io
import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.record.loggers import CSVLogger

from iwvi.planning import ObjectiveEstimator, SACConfig, SACPlanner
from iwvi.tasks import CartpoleSwingUp, TaskFamilyEnv, ViscousPendulum

TINY = {"hidden": (32, 32), "batch_size": 32}


class StillEnv(EnvBase):
    """Reward ``-a²`` on a random 2-d observation, 10-step episodes: J ≤ 0, and J = 0 exactly
    for the policy whose mean action is 0."""

    horizon = 10

    def __init__(self, batch: int) -> None:
        super().__init__(batch_size=torch.Size([batch]))
        bs = self.batch_size
        self.observation_spec = Composite(
            observation=Unbounded(shape=(batch, 2)),
            step_count=Unbounded(shape=(batch, 1), dtype=torch.int64),
            shape=bs,
        )
        self.action_spec = Bounded(-1.0, 1.0, shape=(batch, 1))
        self.reward_spec = Unbounded(shape=(batch, 1))
        flag = Categorical(2, shape=(batch, 1), dtype=torch.bool)
        self.full_done_spec = Composite(
            done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=bs
        )
        self.rng = torch.Generator()

    def _set_seed(self, seed):
        self.rng.manual_seed(int(seed))

    def _obs(self):
        return torch.randn(self.batch_size[0], 2, generator=self.rng)

    def _reset(self, tensordict=None, **kwargs):
        n = self.batch_size[0]
        zeros = torch.zeros(n, 1, dtype=torch.bool)
        return TensorDict(
            observation=self._obs(),
            step_count=torch.zeros(n, 1, dtype=torch.int64),
            done=zeros,
            terminated=zeros.clone(),
            truncated=zeros.clone(),
            batch_size=self.batch_size,
        )

    def _step(self, tensordict):
        steps = tensordict["step_count"] + 1
        end = steps >= self.horizon
        return TensorDict(
            observation=self._obs(),
            step_count=steps,
            reward=-tensordict["action"].square(),
            done=end,
            terminated=torch.zeros_like(end),
            truncated=end,
            batch_size=self.batch_size,
        )


def still_actor_state(planner):
    """The planner's policy state with the actor's output layer zeroed (mean action 0)."""
    state = {k: v.clone() for k, v in planner.policy_state().items()}
    last = max(k.split(".mlp.")[1].split(".")[0] for k in state if k.startswith("actor"))
    for key in state:
        if key.startswith("actor") and f".mlp.{last}." in key:
            state[key].zero_()
    return state


def test_degrading_phase_returns_the_best_checked_iterate():
    env, estimator = StillEnv(4), ObjectiveEstimator(StillEnv(16), gamma=0.9, max_steps=10)
    start = still_actor_state(SACPlanner(env, SACConfig(**TINY)))
    # a critic learning rate that makes the critic diverge: the actor follows its garbage
    cfg = SACConfig(
        **TINY, critic_lr=1.0, warmup_transitions=0, total_transitions=96, check_every=32
    )
    planner = SACPlanner(env, cfg, init_state=start, objective=estimator)
    stats = planner.train(progress=False)
    means = [c.mean for c in planner.checks]
    assert [c.transitions for c in planner.checks] == [0, 32, 64, 96]
    assert means[0] == 0.0 and max(means) == 0.0 and means[-1] < -1e-3, means
    assert planner.kept_check is planner.checks[0]
    assert stats["objective"] == 0.0 and stats["objective_last"] == means[-1]
    assert stats["kept_transitions"] == 0 and stats["objective_checks"] == 4
    # the returned policy is the kept iterate: same J, same networks, its (empty) Adam state
    assert estimator.estimate(planner.policy).mean == 0.0
    for key, value in start.items():
        torch.testing.assert_close(planner.policy_state()[key], value, rtol=0, atol=0)
    assert planner.optimizer.state_dict()["state"] == {}
    assert planner.transitions == 96  # the counters and the replay buffer are kept


def test_check_patience_ends_a_degrading_phase_early_with_its_best_iterate():
    env, estimator = StillEnv(4), ObjectiveEstimator(StillEnv(16), gamma=0.9, max_steps=10)
    start = still_actor_state(SACPlanner(env, SACConfig(**TINY)))
    degrading = dict(critic_lr=1.0, warmup_transitions=0, total_transitions=320, check_every=32)
    cfg = SACConfig(**TINY, **degrading, check_patience=2)
    planner = SACPlanner(env, cfg, init_state=start, objective=estimator)
    stats = planner.train(progress=False)
    # the start (J = 0) is the best; two checks that do not beat it end the phase
    assert [c.transitions for c in planner.checks] == [0, 32, 64]
    assert stats["transitions"] == 64 < 320 and planner.kept_check is planner.checks[0]
    assert estimator.estimate(planner.policy).mean == 0.0
    # without patience the same phase runs its whole budget
    full = SACPlanner(env, SACConfig(**TINY, **degrading), init_state=start, objective=estimator)
    assert full.train(progress=False)["transitions"] == 320


def test_checks_do_not_change_the_training_trajectory():
    def run(objective):
        env = TaskFamilyEnv(ViscousPendulum(), [2])
        cfg = SACConfig(**TINY, warmup_transitions=32, total_transitions=128, check_every=32)
        planner = SACPlanner(env, cfg, objective=objective)
        return planner, planner.train(progress=False)

    estimator = ObjectiveEstimator(TaskFamilyEnv(ViscousPendulum(), [4]), 0.99, max_steps=20)
    (plain, plain_stats), (checked, stats) = run(None), run(estimator)
    assert plain.checks == [] and "objective" not in plain_stats
    # cold start: no check of the initial policy, nor during the warm-up (no updates yet)
    assert [c.transitions for c in checked.checks] == [64, 96, 128]
    for key in ("loss_actor", "loss_qvalue", "reward"):
        assert stats[key] == plain_stats[key]
    a, b = plain.replay_buffer[:], checked.replay_buffer[:]
    for key in a.keys(True, True):
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    kept = max(checked.checks, key=lambda c: c.mean)
    assert checked.kept_check == kept and stats["objective"] == kept.mean
    assert estimator.estimate(checked.policy).mean == kept.mean


def test_check_every_zero_is_off():
    env = TaskFamilyEnv(ViscousPendulum(), [2])
    estimator = ObjectiveEstimator(TaskFamilyEnv(ViscousPendulum(), [2]), 0.99, max_steps=5)
    cfg = SACConfig(**TINY, warmup_transitions=16, total_transitions=64, check_every=0)
    planner = SACPlanner(env, cfg, objective=estimator)
    assert "objective" not in planner.train(progress=False) and planner.checks == []


def trained(seed=0, **overrides):
    env = TaskFamilyEnv(ViscousPendulum(), [2])
    cfg = SACConfig(**TINY, warmup_transitions=32, total_transitions=64, **overrides)
    planner = SACPlanner(env, cfg, seed=seed)
    planner.train(progress=False)
    return planner


def test_warm_start_modes():
    first = trained()
    env = TaskFamilyEnv(ViscousPendulum(), [2])
    full = first.warm_start_state()
    opt = SACPlanner(
        env, SACConfig(**TINY, actor_lr=1e-3, warm_start="warm_optimizer"), init_state=full
    )
    ref_state = first.optimizer.state_dict()["state"]
    got_state = opt.optimizer.state_dict()["state"]
    assert set(got_state) == set(ref_state) and len(ref_state) > 0
    for i in ref_state:
        for name in ref_state[i]:
            torch.testing.assert_close(got_state[i][name], ref_state[i][name], rtol=0, atol=0)
    assert opt.optimizer.param_groups[0]["lr"] == 1e-3  # this planner's hyperparameters
    warm = SACPlanner(env, SACConfig(**TINY), init_state=full)
    assert warm.optimizer.state_dict()["state"] == {}  # "warm": networks only

    cold_cfg = SACConfig(**TINY, warm_start="cold_critic")
    cold = SACPlanner(env, cold_cfg, init_state=full, seed=5)
    fresh = SACPlanner(env, SACConfig(**TINY), seed=5)
    for key, value in cold.policy_state().items():
        ref = first.policy_state() if key.startswith("actor") else fresh.policy_state()
        torch.testing.assert_close(value, ref[key], rtol=0, atol=0, msg=key)

    with pytest.raises(ValueError, match="warm_optimizer"):
        SACPlanner(
            env, SACConfig(**TINY, warm_start="warm_optimizer"), init_state=first.policy_state()
        )
    with pytest.raises(ValueError, match="warm_start="):
        SACConfig(warm_start="hot")


def test_states_load_with_weights_only():
    planner = trained()
    for state in (planner.warm_start_state(), planner.state_dict(), planner.policy_state()):
        buffer = io.BytesIO()
        torch.save(state, buffer)
        buffer.seek(0)
        torch.load(buffer, weights_only=True)
    # the warm-start state is a copy: training on does not change it
    full = planner.warm_start_state()
    key = next(iter(full["policy"]))
    before = full["policy"][key].clone()
    planner.train(32, progress=False)
    torch.testing.assert_close(full["policy"][key], before, rtol=0, atol=0)


@pytest.mark.parametrize("update", ["fused", "sacloss"])
def test_angle_features_see_angles_periodically_beyond_the_bound(update):
    family = CartpoleSwingUp()
    env = TaskFamilyEnv(family, [3])
    cfg = SACConfig(**TINY, warmup_transitions=32, total_transitions=96, angle_features=True)
    planner = SACPlanner(env, SACConfig(**{**cfg.__dict__, "update": update, "bf16": False}))
    stats = planner.train(progress=False)
    assert math.isfinite(stats["loss_qvalue"]) and planner.features is not None
    obs = env.reset()
    far = obs.clone()
    obs["observation"][:, 2] = 100.0  # beyond 2 turns: the bounded angle saturates
    far["observation"][:, 2] = 100.0 + 2 * math.pi
    near = obs.clone()
    near["observation"][:, 2] = 2 * math.pi  # one turn: not the same as upright
    upright = obs.clone()
    upright["observation"][:, 2] = 0.0
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        actions = [planner.policy(td)["action"] for td in (obs, far, near, upright)]
    torch.testing.assert_close(actions[0], actions[1], rtol=1e-5, atol=1e-5)
    assert not torch.allclose(actions[2], actions[3])


def test_angle_feature_arguments():
    env = TaskFamilyEnv(ViscousPendulum(), [2])
    with pytest.raises(ValueError, match="angle_features"):
        SACPlanner(env, SACConfig(**TINY), angle_dims=(0,))
    with pytest.raises(ValueError, match="angle_turns="):
        SACConfig(angle_turns=0.0)
    default = SACPlanner(env, SACConfig(**TINY))
    assert default.features is None
    assert not any("features" in key for key in default.policy_state())


def test_log_prefix_and_no_nan_in_the_progress_bar(tmp_path, capsys):
    env = TaskFamilyEnv(ViscousPendulum(), [2])
    estimator = ObjectiveEstimator(TaskFamilyEnv(ViscousPendulum(), [2]), 0.99, max_steps=5)
    logger = CSVLogger("sac", log_dir=str(tmp_path))
    cfg = SACConfig(
        **TINY, warmup_transitions=32, total_transitions=64, log_interval=16, check_every=32
    )
    planner = SACPlanner(env, cfg, logger=logger, objective=estimator, log_prefix="it1/sac")
    planner.train(progress=True)  # no episode ends in 32 steps: episode_return is NaN
    err = capsys.readouterr().err
    assert "reward=" in err and "nan" not in err
    logged = {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.csv")}
    for name in ("loss_qvalue", "objective", "objective_stderr", "objective_kept"):
        assert any(path.endswith(f"it1/sac/{name}.csv") for path in logged), (name, logged)
    assert not any("episode_return" in path for path in logged)


def test_angle_features_are_a_no_op_for_a_family_without_angles():
    from iwvi.planning.modules import resolve_angle_dims

    class NoAngles(ViscousPendulum):
        angle_dims = ()

    env = TaskFamilyEnv(NoAngles(), [2])
    assert resolve_angle_dims(env, True) == ()
    cfg = SACConfig(**TINY, warmup_transitions=8, total_transitions=16, angle_features=True)
    planner = SACPlanner(env, cfg)
    assert planner.features is None and planner.train(progress=False)["transitions"] == 16
