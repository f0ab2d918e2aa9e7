"""Collect, split, save and load offline meta-RL datasets (the paper's Sect. V)."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data import Bounded
from torchrl.envs.utils import RandomPolicy

from iwvi.data.storage import read_tensordict_dir, write_dir_atomic
from iwvi.data.validate import DatasetError, OfflineKeys, key_name, validate_dataset
from iwvi.tasks.base import TaskFamily
from iwvi.tasks.env import TaskFamilyEnv
from iwvi.tasks.laws import ParamLaw

__all__ = [
    "collect_offline_dataset",
    "describe_dataset",
    "load_dataset",
    "save_dataset",
    "split_tasks",
]

_INFO_FILE = "iwvi_dataset.json"


def collect_offline_dataset(
    family: TaskFamily,
    num_tasks: int = 100,
    num_transitions: int = 200,
    policy: TensorDictModuleBase | None = None,
    seed: int = 0,
    device: torch.device | str = "cpu",
    action_scale: float = 1.0,
    initial_law: ParamLaw | None = None,
) -> TensorDict:
    """Collects ``num_tasks`` tasks × ``num_transitions`` transitions in one batched rollout.

    Each task draws its parameters once; all tasks step together in one
    :class:`~iwvi.tasks.TaskFamilyEnv`. The behaviour policy is uniform random by default
    (over the fraction ``action_scale`` of the action range, around its centre) and may be
    any TorchRL policy reading ``"observation"`` and writing ``"action"``. Episodes start
    from the family's initial law, or from ``initial_law`` (a law of ``state_dim`` states)
    when given: data that start elsewhere than the tasks they will be evaluated on.

    Returns a TensorDict of batch ``[M, N]`` in the layout checked by
    :func:`~iwvi.data.validate_dataset`, with ``task_index`` and the true ``task_params``.

    Example:
        >>> from iwvi.tasks import ViscousPendulum
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=4, num_transitions=10)
        >>> data["observation"].shape
        torch.Size([4, 10, 2])
        >>> weak = collect_offline_dataset(ViscousPendulum(), 4, 10, action_scale=0.25)
        >>> bool(weak["action"].abs().max() <= 0.25 * ViscousPendulum().action_high.max())
        True
        >>> from iwvi.tasks.laws import UniformBox
        >>> down = UniformBox([2.8, -0.5], [3.5, 0.5])  # hanging down (θ ≈ π), slow
        >>> start = collect_offline_dataset(ViscousPendulum(), 4, 1, initial_law=down)
        >>> bool(down.contains(start["observation"][:, 0]).all())
        True
    """
    if num_tasks < 2:
        raise ValueError(f"num_tasks={num_tasks}; expected at least 2")
    if num_transitions < 1:
        raise ValueError(f"num_transitions={num_transitions}; expected at least 1")
    if not 0 < action_scale <= 1:
        raise ValueError(f"action_scale={action_scale}; expected in (0, 1]")
    if policy is not None and action_scale != 1:
        raise ValueError("action_scale scales the default random policy; got a policy too")
    generator = torch.Generator(device=device).manual_seed(seed)
    params = family.sample_params((num_tasks,), generator)
    env = TaskFamilyEnv(
        family, batch_size=[num_tasks], device=device, params=params, initial_law=initial_law
    )
    env.set_seed(seed + 1)
    if policy is None:
        policy = RandomPolicy(scaled_box(env.action_spec, action_scale))
    with torch.random.fork_rng(devices=[]), torch.no_grad():
        torch.manual_seed(seed + 2)
        rollout = env.rollout(num_transitions, policy, break_when_any_done=False)
    data = TensorDict(
        {
            OfflineKeys.observation: rollout["observation"],
            OfflineKeys.action: family.clip_action(rollout["action"]),
            OfflineKeys.next_observation: rollout["next", "observation"],
            OfflineKeys.reward: rollout["next", "reward"],
            OfflineKeys.done: rollout["next", "done"],
            OfflineKeys.task_index: torch.arange(num_tasks, device=device)
            .unsqueeze(-1)
            .expand(num_tasks, num_transitions)
            .clone(),
            OfflineKeys.task_params: rollout["task_params"],
        },
        batch_size=[num_tasks, num_transitions],
        device=device,
    )
    return validate_dataset(data, family)


def scaled_box(spec: Bounded, scale: float) -> Bounded:
    """The box of ``spec`` shrunk by ``scale`` around its centre (``spec`` itself at 1).

    Example:
        >>> box = Bounded(low=-2.0, high=4.0, shape=(1,))
        >>> small = scaled_box(box, 0.5)
        >>> small.space.low.item(), small.space.high.item()
        (-0.5, 2.5)
    """
    if scale == 1:
        return spec
    low, high = spec.space.low, spec.space.high
    centre, half = (low + high) / 2, (high - low) / 2 * scale
    return Bounded(
        low=centre - half,
        high=centre + half,
        shape=spec.shape,
        device=spec.device,
        dtype=spec.dtype,
    )


def split_tasks(
    data: TensorDictBase, num_validation: int = 20
) -> tuple[TensorDictBase, TensorDictBase]:
    """Splits by task: the first ``num_validation`` tasks validate, the rest train (the paper's Sect. V).

    Example:
        >>> from iwvi.tasks import ViscousPendulum
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=10, num_transitions=3)
        >>> train, valid = split_tasks(data, num_validation=2)
        >>> train.batch_size, valid.batch_size
        (torch.Size([8, 3]), torch.Size([2, 3]))
    """
    num_tasks = data.batch_size[0]
    if not 1 <= num_validation < num_tasks:
        raise ValueError(
            f"num_validation={num_validation}; expected 1 <= num_validation < M={num_tasks}"
        )
    return data[num_validation:], data[:num_validation]


def save_dataset(
    data: TensorDictBase,
    path: str | Path,
    info: dict | None = None,
    overwrite: bool = False,
) -> Path:
    """Validates and saves a dataset as a TensorDict memmap directory.

    An existing path is never replaced unless ``overwrite=True``. ``info`` (family name,
    seed, behaviour policy, ...) is stored as JSON beside the tensors. The directory is
    written under a temporary name and renamed into place when complete, so an interrupted
    save leaves ``path`` absent (or, with ``overwrite``, the earlier copy).

    Example:
        >>> import tempfile
        >>> from iwvi.tasks import ViscousPendulum
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=2, num_transitions=3)
        >>> path = save_dataset(data, Path(tempfile.mkdtemp()) / "ds", info={"seed": 0})
        >>> load_dataset(path)[1]
        {'seed': 0}
    """
    validate_dataset(data)
    text = json.dumps(info or {}, indent=2, sort_keys=True)

    def write(directory: Path) -> None:
        data.memmap(directory, existsok=True)
        (directory / _INFO_FILE).write_text(text)

    return write_dir_atomic(path, write, overwrite)


def load_dataset(path: str | Path, family: TaskFamily | None = None) -> tuple[TensorDict, dict]:
    """Loads a dataset saved by :func:`save_dataset` (or any memmap in the same layout).

    The directory is only read: JSON metadata, then each tensor file, read-only, after its
    size is checked against ``meta.json``; a field that is not a plain tensor (a pickle, for
    one) is refused unread. The data are validated (against ``family`` when given) before
    they are returned in memory with the stored info dict. Every fault is a
    :class:`~iwvi.data.DatasetError` naming the key.
    """
    path = Path(path)
    if not path.is_dir():
        raise DatasetError(f"dataset path {str(path)!r} is not a directory")
    data = read_tensordict_dir(path)
    info_file = path / _INFO_FILE
    try:
        info = json.loads(info_file.read_text()) if info_file.exists() else {}
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DatasetError(f"dataset info {str(info_file)!r} is not valid JSON: {err}") from None
    return validate_dataset(data, family), info


def describe_dataset(data: TensorDictBase) -> str:
    """A short human-readable summary: sizes, state/action ranges, reward, parameters."""
    num_tasks, num_transitions = data.batch_size
    lines = [f"offline dataset: {num_tasks} tasks × {num_transitions} transitions"]
    for key in (OfflineKeys.observation, OfflineKeys.action, OfflineKeys.reward):
        value = data.get(key).flatten(0, 1)
        lo, hi = value.min(0).values.tolist(), value.max(0).values.tolist()
        mean = value.mean(0).tolist()
        fmt = lambda xs: "[" + ", ".join(f"{x:.3f}" for x in xs) + "]"  # noqa: E731
        lines.append(f"  {key_name(key):<12} min {fmt(lo)} max {fmt(hi)} mean {fmt(mean)}")
    if OfflineKeys.task_params in data.keys():
        params = data[OfflineKeys.task_params][:, 0]
        lines.append(
            f"  task_params  min {params.min(0).values.tolist()} max {params.max(0).values.tolist()}"
        )
    return "\n".join(lines)
