"""The planner's bookkeeping: running means of the logged quantities and the returns of the
finished episodes, the checks of the objective with the best iterate of a planning phase, and
copying states in and out."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey

from iwvi.config.sac import WARM_START_MODES

__all__ = [
    "NETWORK_PREFIXES",
    "IterateSelector",
    "ObjectiveCheck",
    "RunningSums",
    "clone_state",
    "finished_episodes",
    "finite",
    "load_actor",
    "load_adam_state",
    "load_networks",
    "load_warm_start",
    "planner_report",
]


ACTOR_PREFIX = "actor_network_params."
"""Where the actor's entries are in a TorchRL ``SACLoss`` state dict."""
NETWORK_PREFIXES = (ACTOR_PREFIX, "qvalue_network_params.", "target_qvalue_network_params.")
"""The entries of a ``SACLoss`` state dict that make a policy state (actor, critics, targets)."""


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


def load_actor(actor: torch.nn.Module, policy_state: Mapping[str, Any]) -> None:
    """Copies the actor of a policy state (or of a ``{"policy", "optimizer"}`` warm-start
    state) into a standalone actor built by :func:`~iwvi.planning.make_sac_modules` with the
    same shapes, in place.

    Example:
        >>> from iwvi.planning import SACConfig, SACPlanner, make_sac_modules
        >>> from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
        >>> env = TaskFamilyEnv(ViscousPendulum(), batch_size=[2])
        >>> planner = SACPlanner(env, SACConfig(hidden=(8,)))
        >>> actor = make_sac_modules(env, hidden=(8,)).actor
        >>> load_actor(actor, planner.warm_start_state())
        >>> w = TensorDict.from_module(actor).flatten_keys(".")
        >>> key = next(iter(w.keys()))
        >>> torch.equal(w[key], planner.policy_state()[ACTOR_PREFIX + key])
        True
    """
    policy = (
        policy_state["policy"] if set(policy_state) == {"policy", "optimizer"} else policy_state
    )
    saved = {k[len(ACTOR_PREFIX) :]: v for k, v in policy.items() if k.startswith(ACTOR_PREFIX)}
    params = TensorDict.from_module(actor).flatten_keys(".")
    if set(params.keys()) != set(saved):
        missing, unexpected = (
            sorted(set(params.keys()) - set(saved)),
            sorted(set(saved) - set(params.keys())),
        )
        raise KeyError(f"actor state mismatch: missing {missing}, unexpected {unexpected}")
    with torch.no_grad():
        for key, value in saved.items():
            params[key].copy_(value)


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


def load_warm_start(
    loss_module: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    state: Mapping[str, Any],
    mode: str,
) -> None:
    """Copies a policy state (or ``{"policy", "optimizer"}``) into a ``SACLoss`` and its Adam.

    ``mode``: ``"warm"`` (actor, critics, targets), ``"warm_optimizer"`` (the same and
    Adam's per-parameter state; needs ``{"policy", "optimizer"}``) or ``"cold_critic"``
    (the actor only). :meth:`iwvi.planning.SACPlanner.warm_start` calls it.
    """
    full = set(state) == {"policy", "optimizer"}
    policy = state["policy"] if full else state
    if mode == "warm":
        load_networks(loss_module, policy, NETWORK_PREFIXES)
    elif mode == "cold_critic":
        actor = {k: v for k, v in policy.items() if k.startswith(ACTOR_PREFIX)}
        load_networks(loss_module, actor, ACTOR_PREFIX)
    elif mode == "warm_optimizer":
        if not full:
            raise ValueError(
                "warm_start='warm_optimizer' needs a warm_start_state() "
                "({'policy', 'optimizer'}); got a policy state without the optimizer"
            )
        load_networks(loss_module, policy, NETWORK_PREFIXES)
        load_adam_state(optimizer, state["optimizer"])
    else:
        raise ValueError(f"warm_start={mode!r}; expected one of {WARM_START_MODES}")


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
        >>> selector.best.mean, selector.snapshot, len(selector.checks), selector.stale_checks
        (-1.0, 1, 3, 1)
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

    def summary(self) -> dict[str, float]:
        """J and its standard error of the best check, J of the last, how many checks, and
        when the best was checked (``objective``, ``objective_stderr``, ``objective_last``,
        ``objective_checks``, ``kept_transitions``)."""
        return {
            "objective": self.best.mean,
            "objective_stderr": self.best.stderr,
            "objective_last": self.checks[-1].mean,
            "objective_checks": len(self.checks),
            "kept_transitions": self.best.transitions,
        }

    @property
    def stale_checks(self) -> int:
        """How many checks came after the best one without beating it."""
        return 0 if self.best is None else len(self.checks) - 1 - self.checks.index(self.best)

    @property
    def last_is_best(self) -> bool:
        """Whether the last checked iterate is the best one."""
        return bool(self.checks) and self.checks[-1] is self.best

    def state_dict(self) -> dict[str, Any]:
        """The checks, the best one's index and its snapshot (for a mid-phase resume)."""
        best = None if self.best is None else self.checks.index(self.best)
        checks = [check._asdict() for check in self.checks]
        return {"checks": checks, "best": best, "snapshot": self.snapshot}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restores a :meth:`state_dict` in place."""
        self.checks = [ObjectiveCheck(**check) for check in state["checks"]]
        best = state["best"]
        self.best = None if best is None else self.checks[best]
        self.snapshot = state["snapshot"]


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

    def state_dict(self) -> dict[str, Any]:
        """The sums and counts (for a mid-phase resume)."""
        return {
            "reward": self.reward,
            "steps": self.steps,
            "returns": self.returns,
            "episodes": self.episodes,
            "losses": dict(self.losses),
            "updates": self.updates,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restores a :meth:`state_dict` in place (tensors onto this object's device)."""
        device = self.reward.device
        self.reward, self.steps = state["reward"].to(device), int(state["steps"])
        self.returns, self.episodes = state["returns"].to(device), state["episodes"].to(device)
        self.losses = {key: value.to(device) for key, value in state["losses"].items()}
        self.updates = int(state["updates"])

    def means(self) -> dict[str, float]:
        """``reward``, ``episode_return`` (NaN if no episode ended), ``loss_actor``,
        ``loss_qvalue`` (NaN before the first update) and any other loss the updates returned,
        averaged over the steps added."""
        nan = float("nan")
        episodes = self.episodes.item()
        out = {
            "reward": self.reward.item() / max(self.steps, 1),
            "episode_return": self.returns.item() / episodes if episodes else nan,
        }
        for key in (
            "loss_actor",
            "loss_qvalue",
            *sorted(set(self.losses) - {"loss_actor", "loss_qvalue"}),
        ):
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


def planner_report(
    bf16: bool,
    compiled: bool,
    counts: Mapping[str, int],
    checks: list[ObjectiveCheck],
    kept: ObjectiveCheck | None,
) -> dict[str, Any]:
    """A planning call's record: the precision of its updates, its diverged (and cut) steps
    and, with objective checks, the checks and the kept one.

    Example:
        >>> planner_report(False, False, {"diverged": 2, "non_finite": 0}, [], None)["phase"]
        {'bf16': False, 'compiled': False, 'diverged_steps': 2, 'non_finite_steps': 0}
    """
    phase = {
        "bf16": bf16,
        "compiled": compiled,
        "diverged_steps": counts["diverged"],
        "non_finite_steps": counts["non_finite"],
    }
    if counts.get("cut"):
        phase["cut_steps"] = counts["cut"]
    out: dict[str, Any] = {"phase": phase}
    if checks:
        out["objective"] = {
            "checks": [check._asdict() for check in checks],
            "kept": kept._asdict(),
        }
    return out
