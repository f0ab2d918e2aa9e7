"""The belief update as a TensorDictModule, for TorchRL pipelines and transforms."""

from __future__ import annotations

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from iwvi.models.belief.base import BeliefUpdater

__all__ = ["BeliefUpdate"]


class BeliefUpdate(TensorDictModuleBase):
    """A :class:`BeliefUpdater` as a TensorDictModule: one belief step per transition.

    Reads ``state_key``, ``action_key``, ``next_state_key`` and the belief sub-tensordict at
    ``belief_key``; writes the updated belief at ``out_key`` (default ``("next", belief_key)``).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from iwvi.models import GaussianDynamicsNet, GridBelief
        >>> updater = GridBelief(GaussianDynamicsNet(2, 1, 1), grid_size=16)
        >>> module = BeliefUpdate(updater)
        >>> td = TensorDict(observation=torch.zeros(3, 2), action=torch.zeros(3, 1),
        ...                 next=TensorDict(observation=torch.ones(3, 2), batch_size=[3]),
        ...                 belief=updater.init_state(3), batch_size=[3])
        >>> module(td)["next", "belief", "loc"].shape
        torch.Size([3, 1])
    """

    def __init__(
        self,
        updater: BeliefUpdater,
        state_key: NestedKey = "observation",
        action_key: NestedKey = "action",
        next_state_key: NestedKey = ("next", "observation"),
        belief_key: NestedKey = "belief",
        out_key: NestedKey | None = None,
    ) -> None:
        super().__init__()
        self.updater = updater
        self.state_key, self.action_key, self.next_state_key = state_key, action_key, next_state_key
        self.belief_key = belief_key
        if out_key is None:
            out_key = ("next", *((belief_key,) if isinstance(belief_key, str) else belief_key))
        self.out_key = out_key
        leaves = list(updater.init_state(1).keys(include_nested=True, leaves_only=True))
        self.in_keys = [state_key, action_key, next_state_key] + [
            _join(belief_key, leaf) for leaf in leaves
        ]
        self.out_keys = [_join(out_key, leaf) for leaf in leaves]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        belief = self.updater.update(
            tensordict.get(self.belief_key),
            tensordict.get(self.state_key),
            tensordict.get(self.action_key),
            tensordict.get(self.next_state_key),
        )
        tensordict.set(self.out_key, belief)
        return tensordict


def _join(prefix: NestedKey, key: NestedKey) -> tuple[str, ...]:
    as_tuple = lambda k: (k,) if isinstance(k, str) else tuple(k)  # noqa: E731
    return (*as_tuple(prefix), *as_tuple(key))
