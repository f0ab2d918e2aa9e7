import math

import pytest
import torch
from tensordict import TensorDict

from iwvi.data import (
    DatasetError,
    collect_offline_dataset,
    describe_dataset,
    load_dataset,
    save_dataset,
    split_tasks,
    validate_dataset,
)
from iwvi.tasks import CartpoleSwingUp, ViscousPendulum


@pytest.fixture(scope="module")
def pendulum_data():
    return collect_offline_dataset(ViscousPendulum(), num_tasks=6, num_transitions=50, seed=0)


def test_layout_and_split(pendulum_data):
    data = pendulum_data
    assert data.batch_size == (6, 50)
    assert data["observation"].shape == (6, 50, 2)
    assert data["next", "reward"].shape == (6, 50, 1)
    assert data["next", "done"].dtype == torch.bool
    assert (data["task_index"] == torch.arange(6).unsqueeze(-1)).all()
    # one task per row: parameters constant along the row, distinct across rows
    params = data["task_params"]
    assert (params == params[:, :1]).all() and params[:, 0].unique().numel() == 6
    # consecutive transitions chain within a task
    torch.testing.assert_close(data["observation"][:, 1:], data["next", "observation"][:, :-1])
    train, valid = split_tasks(data, num_validation=2)
    assert (valid["task_index"][:, 0] == torch.tensor([0, 1])).all()
    assert train.batch_size == (4, 50)


def test_same_seed_same_dataset_different_seed_different():
    family = CartpoleSwingUp()
    a = collect_offline_dataset(family, num_tasks=3, num_transitions=20, seed=5)
    b = collect_offline_dataset(family, num_tasks=3, num_transitions=20, seed=5)
    c = collect_offline_dataset(family, num_tasks=3, num_transitions=20, seed=6)
    assert (a == b).all()
    assert not torch.equal(a["action"], c["action"])
    assert not torch.equal(a["task_params"], c["task_params"])


def test_collection_with_a_torchrl_policy():
    from tensordict.nn import TensorDictModule

    class Constant(torch.nn.Module):
        def forward(self, obs):
            return torch.full((*obs.shape[:-1], 1), 5.0)  # outside the bounds: clipped

    policy = TensorDictModule(Constant(), in_keys=["observation"], out_keys=["action"])
    data = collect_offline_dataset(ViscousPendulum(), num_tasks=2, num_transitions=5, policy=policy)
    assert (data["action"] == 2.0).all()


def test_save_load_round_trip_and_no_overwrite(tmp_path, pendulum_data):
    path = save_dataset(pendulum_data, tmp_path / "ds", info={"task": "pendulum", "seed": 0})
    loaded, info = load_dataset(path, ViscousPendulum())
    assert (loaded == pendulum_data).all()
    assert info == {"task": "pendulum", "seed": 0}
    with pytest.raises(FileExistsError, match="already exists"):
        save_dataset(pendulum_data, path)
    loaded_again, _ = load_dataset(path)
    assert (loaded_again == pendulum_data).all()  # the refused save left it intact
    save_dataset(pendulum_data[:3], path, overwrite=True)
    assert load_dataset(path)[0].batch_size == (3, 50)


def test_describe(pendulum_data):
    text = describe_dataset(pendulum_data)
    assert "6 tasks × 50 transitions" in text and "task_params" in text


def _corrupt(data, key, value):
    data = data.clone()
    data.set(key, value)
    return data


BAD_CASES = {
    "nan observation": (
        lambda d: _corrupt(
            d, "observation", d["observation"].index_fill(2, torch.tensor([0]), float("nan"))
        ),
        "'observation' has .* NaN/inf",
    ),
    "inf reward": (
        lambda d: _corrupt(
            d, ("next", "reward"), torch.full_like(d["next", "reward"], float("inf"))
        ),
        "'next/reward' has .* NaN/inf",
    ),
    "missing key": (lambda d: d.exclude(("next", "observation")), "missing key 'next/observation'"),
    "int actions": (
        lambda d: _corrupt(d, "action", d["action"].long()),
        "'action' has dtype torch.int64; expected a float",
    ),
    "float done": (
        lambda d: _corrupt(d, ("next", "done"), d["next", "done"].float()),
        "'next/done' has dtype torch.float32; expected torch.bool",
    ),
    "wrong next-state size": (
        lambda d: _corrupt(d, ("next", "observation"), torch.zeros(*d.batch_size, 3)),
        r"'next/observation' has shape \(6, 50, 3\); expected \[6, 50, S=2\]",
    ),
    "wrong reward shape": (
        lambda d: _corrupt(d, ("next", "reward"), torch.zeros(*d.batch_size, 2)),
        r"'next/reward' has shape \(6, 50, 2\)",
    ),
    "one task": (lambda d: d[:1], "M=1 task"),
    "flat batch": (lambda d: d.reshape(-1), "expected \\[M, N\\]"),
    "zero transitions": (lambda d: d[:, :0], "N=0 transitions"),
    "actions outside bounds": (
        lambda d: _corrupt(d, "action", d["action"] * 3),
        "'action' has .* outside the bounds",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_bad_datasets_are_rejected_with_named_errors(case, pendulum_data, tmp_path):
    make_bad, message = BAD_CASES[case]
    bad = make_bad(pendulum_data)
    with pytest.raises(DatasetError, match=message):
        validate_dataset(bad, ViscousPendulum())
    # the loader refuses it too, before returning anything
    if bad.batch_dims == 2 and bad.numel() > 0:
        bad.memmap(tmp_path / "bad")
        with pytest.raises(DatasetError):
            load_dataset(tmp_path / "bad", ViscousPendulum())


def test_state_and_action_sizes_checked_against_family(pendulum_data):
    with pytest.raises(DatasetError, match="state size 2; task family 'cartpole' expects 4"):
        validate_dataset(pendulum_data, CartpoleSwingUp())


def test_non_tensordict_rejected():
    with pytest.raises(DatasetError, match="must be a TensorDict"):
        validate_dataset({"observation": torch.zeros(2, 2, 2)})
    with pytest.raises(DatasetError, match="is not a directory"):
        load_dataset("/nonexistent/path")
    td = TensorDict({"observation": torch.zeros(2, 3, 2)}, batch_size=[2, 3])
    with pytest.raises(DatasetError, match="missing key 'action'"):
        validate_dataset(td)


def test_action_scale_narrows_the_behaviour_and_its_reach():
    family = ViscousPendulum()
    full = collect_offline_dataset(family, num_tasks=20, num_transitions=200, seed=3)
    again = collect_offline_dataset(family, 20, 200, seed=3, action_scale=1.0)
    weak = collect_offline_dataset(family, 20, 200, seed=3, action_scale=0.2)
    assert torch.equal(full["action"], again["action"])  # scale 1 is the default behaviour
    assert weak["action"].abs().max() <= 0.2 * family.action_high.max() + 1e-6
    # weak torques move the pendulum far less: its angular speeds stay smaller
    speed = lambda data: data["observation"][..., 1].abs().mean()  # noqa: E731
    assert speed(weak) < 0.5 * speed(full)


@pytest.mark.parametrize("scale", [0.0, 1.5])
def test_action_scale_out_of_range_is_a_named_error(scale):
    from iwvi.config import DataConfig

    with pytest.raises(ValueError, match="action_scale"):
        DataConfig(action_scale=scale)
    with pytest.raises(ValueError, match="action_scale"):
        collect_offline_dataset(ViscousPendulum(), 4, 10, action_scale=scale)


def test_initial_law_moves_where_the_offline_episodes_start():
    from iwvi.tasks import UniformBox

    family = ViscousPendulum()
    down = UniformBox([0.9 * math.pi, -0.5], [1.1 * math.pi, 0.5])  # hanging, nearly still
    data = collect_offline_dataset(family, num_tasks=20, num_transitions=200, seed=3)
    shifted = collect_offline_dataset(family, 20, 200, seed=3, initial_law=down, action_scale=0.5)
    assert bool(down.contains(shifted["observation"][:, 0]).all())
    assert not bool(down.contains(data["observation"][:, 0]).all())
    # from rest at the bottom, half-strength random torques never bring it near upright
    upright = lambda d: (d["observation"][..., 0].remainder(2 * math.pi) - math.pi).abs()  # noqa: E731
    assert bool((upright(data) > 0.75 * math.pi).any())
    assert not bool((upright(shifted) > 0.75 * math.pi).any())


def test_an_initial_law_of_the_wrong_size_is_a_named_error():
    from iwvi.tasks import UniformBox

    with pytest.raises(ValueError, match=r"initial_law has 3 dimension\(s\); expected .*=2"):
        collect_offline_dataset(ViscousPendulum(), 4, 10, initial_law=UniformBox([0] * 3, [1] * 3))


def test_a_run_collects_from_its_initial_box_and_records_it(tmp_path):
    from iwvi.config import DataConfig, RunConfig
    from iwvi.trainers.run_dir import make_offline_data

    box = DataConfig(num_tasks=6, num_transitions=5, num_validation=2)
    box.initial_low, box.initial_high = [3.0, -0.5], [3.3, 0.5]
    config = RunConfig(task="pendulum", data=box)
    family, data = make_offline_data(config, tmp_path)
    first = data["observation"][:, 0]
    assert bool(((first >= torch.tensor([3.0, -0.5])) & (first <= torch.tensor([3.3, 0.5]))).all())
    _, info = load_dataset(tmp_path / "offline_data", family)
    assert info["initial_box"] == [[3.0, -0.5], [3.3, 0.5]]
