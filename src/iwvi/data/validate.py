"""The one dataset validator: every loader and consumer of offline data calls it."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from iwvi.tasks.base import TaskFamily

__all__ = ["DatasetError", "OfflineKeys", "key_name", "validate_dataset"]


class DatasetError(ValueError):
    """An offline dataset does not have the expected layout; the message names the key."""


class OfflineKeys:
    """Keys of the offline-data layout (TorchRL's transition layout over ``[M, N]``)."""

    observation = "observation"
    action = "action"
    next_observation = ("next", "observation")
    reward = ("next", "reward")
    done = ("next", "done")
    task_index = "task_index"
    # Ground truth for analysis only: no learning code reads it.
    task_params = "task_params"

    required = (observation, action, next_observation, reward, done)


def key_name(key) -> str:
    """``"next/reward"`` for ``("next", "reward")``: how error messages name a key."""
    return key if isinstance(key, str) else "/".join(key)


def validate_dataset(
    data: TensorDictBase, family: TaskFamily | None = None, check_action_bounds: bool = True
) -> TensorDictBase:
    """Checks an offline dataset and returns it unchanged, or raises :class:`DatasetError`.

    The layout is a TensorDict of batch ``[M, N]`` (tasks × transitions) with float
    ``observation [M, N, S]``, ``action [M, N, A]``, ``("next", "observation") [M, N, S]``,
    ``("next", "reward") [M, N, 1]`` and bool ``("next", "done") [M, N, 1]`` (float means
    ``torch.float32``, the models' dtype; ``S, A >= 1``); optional
    ``task_params [M, N, P]`` and ``task_index [M, N]``. All values must be finite, there must
    be at least 2 tasks and 1 transition per task, and, when ``family`` is given, the state
    and action sizes must match it and the actions must lie in its bounds.

    Example:
        >>> from iwvi.data import collect_offline_dataset
        >>> from iwvi.tasks import ViscousPendulum
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=3, num_transitions=4)
        >>> validate_dataset(data, ViscousPendulum()).batch_size
        torch.Size([3, 4])
    """
    if not isinstance(data, TensorDictBase):
        raise DatasetError(f"dataset must be a TensorDict, got {type(data).__name__}")
    if data.batch_dims != 2:
        raise DatasetError(
            f"dataset batch_size is {tuple(data.batch_size)}; expected [M, N] (tasks × transitions)"
        )
    if any(size < 0 for size in data.batch_size):  # a lazy stack of tasks of different N
        raise DatasetError(
            f"dataset batch_size is {tuple(data.batch_size)}: the tasks have different numbers "
            "of transitions (ragged); expected [M, N] with N transitions in every task"
        )
    num_tasks, num_transitions = data.batch_size
    if num_tasks < 2:
        raise DatasetError(f"dataset has M={num_tasks} task(s); expected at least 2")
    if num_transitions < 1:
        raise DatasetError(f"dataset has N={num_transitions} transitions per task; expected >= 1")
    keys = set(data.keys(include_nested=True, leaves_only=True))
    for key in OfflineKeys.required:
        if key not in keys:
            raise DatasetError(f"dataset is missing key {key_name(key)!r}")

    def tensor(key, floating: bool = True) -> torch.Tensor:
        try:
            value = data.get(key)
        except RuntimeError as err:  # a lazy stack whose tasks disagree on this key's shape
            raise DatasetError(
                f"key {key_name(key)!r} has shapes that differ across tasks (ragged): {err}"
            ) from None
        if not isinstance(value, torch.Tensor):
            raise DatasetError(
                f"key {key_name(key)!r} holds {type(value).__name__}; expected a tensor"
            )
        if floating and value.dtype != torch.float32:
            raise DatasetError(
                f"key {key_name(key)!r} has dtype {value.dtype}; expected a float tensor of "
                "dtype torch.float32 (the models' dtype)"
            )
        if floating and not torch.isfinite(value).all():
            bad = (~torch.isfinite(value)).sum().item()
            raise DatasetError(f"key {key_name(key)!r} has {bad} NaN/inf value(s); expected finite")
        return value

    def check_shape(key, value: torch.Tensor, trailing: tuple[int, ...] | None, what: str):
        bad_size = value.dim() == 3 and value.shape[2] < 1
        if (
            value.dim() != 3
            or bad_size
            or (trailing is not None and tuple(value.shape[2:]) != trailing)
        ):
            expected = f"[{num_tasks}, {num_transitions}, {what}]"
            raise DatasetError(
                f"key {key_name(key)!r} has shape {tuple(value.shape)}; expected {expected}"
            )

    obs = tensor(OfflineKeys.observation)
    check_shape(OfflineKeys.observation, obs, None, "S")
    state_dim = obs.shape[-1]
    next_obs = tensor(OfflineKeys.next_observation)
    check_shape(OfflineKeys.next_observation, next_obs, (state_dim,), f"S={state_dim}")
    action = tensor(OfflineKeys.action)
    check_shape(OfflineKeys.action, action, None, "A")
    check_shape(OfflineKeys.reward, tensor(OfflineKeys.reward), (1,), "1")
    done = tensor(OfflineKeys.done, floating=False)
    if done.dtype != torch.bool:
        raise DatasetError(f"key 'next/done' has dtype {done.dtype}; expected torch.bool")
    check_shape(OfflineKeys.done, done, (1,), "1")
    if OfflineKeys.task_params in keys:
        check_shape(OfflineKeys.task_params, tensor(OfflineKeys.task_params), None, "P")
    if OfflineKeys.task_index in keys:
        index = tensor(OfflineKeys.task_index, floating=False)
        integer = not index.dtype.is_floating_point and not index.dtype.is_complex
        integer = integer and index.dtype != torch.bool
        if not integer or tuple(index.shape) != (num_tasks, num_transitions):
            raise DatasetError(
                f"key 'task_index' has shape {tuple(index.shape)} and dtype {index.dtype}; "
                f"expected an integer tensor of shape [{num_tasks}, {num_transitions}]"
            )

    if family is not None:
        if state_dim != family.state_dim:
            raise DatasetError(
                f"key 'observation' has state size {state_dim}; task family {family.name!r} "
                f"expects {family.state_dim}"
            )
        if action.shape[-1] != family.action_dim:
            raise DatasetError(
                f"key 'action' has action size {action.shape[-1]}; task family {family.name!r} "
                f"expects {family.action_dim}"
            )
        if check_action_bounds:
            low, high = family.action_low.to(action), family.action_high.to(action)
            outside = ((action < low - 1e-6) | (action > high + 1e-6)).any(-1)
            if outside.any():
                m, n = (int(i) for i in outside.nonzero()[0])
                raise DatasetError(
                    f"key 'action' has {int(outside.sum())} value(s) outside the bounds "
                    f"[{low.tolist()}, {high.tolist()}] of {family.name!r}, first at task {m}, "
                    f"transition {n}: {action[m, n].tolist()}"
                )
    return data
