"""The planner's bookkeeping: running means of the logged quantities and the returns of the
finished episodes, the checks of the objective with the best iterate of a planning phase, and
copying states in and out."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

__all__ = [
    "IterateSelector",
    "ObjectiveCheck",
    "RunningSums",
    "clone_state",
    "finished_episodes",
    "finite",
    "load_adam_state",
    "load_networks",
]


def clone_state(state: Any) -> Any:
    """A copy of a nest of dicts / lists / tuples whose tensors are cloned (detached).

    Example:
        >>> a = {"w": torch.zeros(2), "step": [1, 2.0]}
        >>> b = clone_state(a)
        >>> b["w"] += 1
        >>> a["w"], b["step"]
        (tensor([0., 0.]), [1, 2.0])
    """
    if isinstance(state, torch.Tensor):
        return state.detach().clone()
    if isinstance(state, Mapping):
        return {key: clone_state(value) for key, value in state.items()}
    if isinstance(state, list | tuple):
        return type(state)(clone_state(value) for value in state)
    return state


def load_networks(
    module: torch.nn.Module, state: Mapping[str, Any], prefixes: str | tuple[str, ...]
) -> None:
    """Copies ``state`` into the entries of ``module.state_dict()`` whose keys start with
    ``prefixes`` (in place); ``state`` must hold exactly those keys.

    Example:
        >>> net = torch.nn.Linear(1, 1)
        >>> load_networks(net, {"weight": torch.ones(1, 1)}, "weight")
        >>> net.weight.item()
        1.0
    """
    own = module.state_dict()
    expected = {key for key in own if key.startswith(prefixes)}
    if set(state) != expected:
        missing, unexpected = sorted(expected - set(state)), sorted(set(state) - expected)
        raise KeyError(f"policy state mismatch: missing {missing}, unexpected {unexpected}")
    module.load_state_dict({**own, **state})


def load_adam_state(optimizer: torch.optim.Optimizer, per_parameter: Mapping[Any, Any]) -> None:
    """Loads an optimiser's per-parameter state (Adam's moments and step: the ``"state"`` of
    its ``state_dict()``, copied) and keeps its own hyperparameters (learning rates, …).

    Example:
        >>> w = torch.nn.Parameter(torch.zeros(1))
        >>> a, b = torch.optim.Adam([w]), torch.optim.Adam([w], lr=0.5)
        >>> w.grad = torch.ones(1); a.step()
        >>> load_adam_state(b, a.state_dict()["state"])
        >>> int(b.state_dict()["state"][0]["step"]), b.param_groups[0]["lr"]
        (1, 0.5)
    """
    own = optimizer.state_dict()
    optimizer.load_state_dict({**own, "state": clone_state(per_parameter)})


class ObjectiveCheck(NamedTuple):
    """One check of the objective J during a planning phase."""

    transitions: int
    """The planner's transition count when the iterate was checked."""
    updates: int
    """Its gradient-update count then."""
    mean: float
    """Estimated J of the iterate."""
    stderr: float
    """Standard error of that estimate."""


class IterateSelector:
    """Keeps the checks of one planning phase and a snapshot of the best-scoring iterate
    (the first of equal scores).

    Example:
        >>> selector = IterateSelector()
        >>> for i, score in enumerate([-3.0, -1.0, -2.0]):
        ...     selector.offer(ObjectiveCheck(i, i, score, 0.1), snapshot=lambda i=i: i)
        >>> selector.best.mean, selector.snapshot, len(selector.checks)
        (-1.0, 1, 3)
    """

    def __init__(self) -> None:
        self.checks: list[ObjectiveCheck] = []
        self.best: ObjectiveCheck | None = None
        self.snapshot: Any = None

    def offer(self, check: ObjectiveCheck, snapshot: Callable[[], Any]) -> None:
        """Records ``check``; calls ``snapshot()`` and keeps its result if it is the best."""
        self.checks.append(check)
        if self.best is None or check.mean > self.best.mean:
            self.best, self.snapshot = check, snapshot()

    @property
    def last_is_best(self) -> bool:
        """Whether the last checked iterate is the best one."""
        return bool(self.checks) and self.checks[-1] is self.best


class RunningSums:
    """Device-side running sums of the logged quantities (synchronised only by :meth:`means`).

    Example:
        >>> sums = RunningSums(torch.device("cpu"))
        >>> sums.means()
        {'reward': 0.0, 'episode_return': nan, 'loss_actor': nan, 'loss_qvalue': nan}
    """

    def __init__(self, device: torch.device) -> None:
        zero = torch.zeros((), device=device)
        self.reward, self.steps = zero.clone(), 0
        self.returns, self.episodes = zero.clone(), zero.clone()
        self.losses: dict[str, torch.Tensor] = {}
        self.updates = 0

    def add_step(
        self,
        td: TensorDictBase,
        finished: tuple[torch.Tensor, torch.Tensor],
        losses: Mapping[str, torch.Tensor],
    ) -> None:
        """Adds one env step: its transitions, the episodes it ended and its update losses."""
        self.reward += td.get(("next", "reward")).mean().to(self.reward.device)
        self.steps += 1
        self.returns += finished[0].to(self.returns.device)
        self.episodes += finished[1].to(self.episodes.device)
        for key, value in losses.items():
            self.losses[key] = self.losses.get(key, 0.0) + value
        self.updates += bool(losses)

    def means(self) -> dict[str, float]:
        """``reward``, ``episode_return`` (NaN if no episode ended), ``loss_actor`` and
        ``loss_qvalue`` (NaN before the first update), averaged over the steps added."""
        nan = float("nan")
        episodes = self.episodes.item()
        out = {
            "reward": self.reward.item() / max(self.steps, 1),
            "episode_return": self.returns.item() / episodes if episodes else nan,
        }
        for key in ("loss_actor", "loss_qvalue"):
            value = self.losses.get(key)
            out[key] = value.item() / self.updates if value is not None else nan
        return out


def finished_episodes(
    td: TensorDictBase, return_key: NestedKey = ("next", "episode_reward")
) -> tuple[torch.Tensor, torch.Tensor]:
    """Sum and count (device tensors) of the returns of the episodes that ended at this step,
    read from a running return (TorchRL's ``RewardSum``) where ``("next", "done")``.

    Example:
        >>> from tensordict import TensorDict
        >>> td = TensorDict(
        ...     {"next": {"episode_reward": torch.tensor([[3.0], [1.0], [-2.0]]),
        ...               "done": torch.tensor([[True], [False], [True]])}}, batch_size=[3])
        >>> finished_episodes(td)
        (tensor(1.), tensor(2))
    """
    done = td.get(("next", "done")).reshape(-1)
    returns = td.get(return_key).reshape(-1)
    return (returns * done).sum(), done.sum()


def finite(scalars: Mapping[str, float]) -> dict[str, float]:
    """The finite entries of ``scalars`` (what a progress bar or a logger shows).

    Example:
        >>> finite({"reward": -1.0, "episode_return": float("nan")})
        {'reward': -1.0}
    """
    return {key: value for key, value in scalars.items() if math.isfinite(value)}
