"""A run's offline dataset as a peer's transitions: flattened over tasks and steps, and,
for a context-conditioned peer, each state augmented with the online belief of its
episode's prefix.

The belief of step ``t`` is what the run's online updater (the one the planned policy
runs on in the real BAMDP) gives after the episode's first ``t`` transitions, so a peer
trained on these transitions sees, at evaluation, the same augmented state it was
trained on. An episode ends at ``("next", "done")``; the next one starts from the prior.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

from iwvi.data.validate import OfflineKeys
from iwvi.models.belief import BeliefUpdater

__all__ = ["BELIEF_KEYS", "peer_transitions", "prefix_beliefs"]

BELIEF_KEYS = (("belief", "loc"), ("belief", "log_var"))
"""The belief entries a context-conditioned peer reads beside ``observation``."""


@torch.no_grad()
def prefix_beliefs(belief: BeliefUpdater, data: TensorDictBase) -> TensorDict:
    """The online belief before and after every transition of ``[M, N]`` offline data.

    All ``M`` tasks step together, one batched belief update per step.

    Returns:
        ``[M, N]`` with ``("belief", "loc" | "log_var")`` before transition ``t`` (the
        prior at an episode's first step) and ``("next", "belief", ...)`` after it.

    Example:
        >>> from iwvi.data import collect_offline_dataset
        >>> from iwvi.models import BAMDPModel
        >>> from iwvi.models.belief import GridBelief
        >>> from iwvi.tasks import ViscousPendulum
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=3, num_transitions=5)
        >>> belief = GridBelief(BAMDPModel(2, 1).decoder, torch.zeros(1), torch.zeros(1), 16)
        >>> beliefs = prefix_beliefs(belief, data)
        >>> beliefs["belief", "loc"].shape, bool((beliefs["belief", "loc"][:, 0] == 0).all())
        (torch.Size([3, 5, 1]), True)
        >>> torch.equal(beliefs["belief", "loc"][:, 1:], beliefs["next", "belief", "loc"][:, :-1])
        True
    """
    num_tasks, num_steps = data.batch_size
    observation = data.get(OfflineKeys.observation)
    action = data.get(OfflineKeys.action)
    next_observation = data.get(OfflineKeys.next_observation)
    done = data.get(OfflineKeys.done).reshape(num_tasks, num_steps, 1)
    prior = belief.init_state([num_tasks])
    current = prior
    before, after = [], []
    for t in range(num_steps):  # the filter is sequential in t; every task is one batch
        before.append(current.select("loc", "log_var"))
        updated = belief.update(current, observation[:, t], action[:, t], next_observation[:, t])
        after.append(updated.select("loc", "log_var"))
        current = torch.where(done[:, t], prior, updated)
    return TensorDict(
        {"belief": torch.stack(before, 1), ("next", "belief"): torch.stack(after, 1)},
        batch_size=[num_tasks, num_steps],
        device=data.device,
    )


def peer_transitions(data: TensorDictBase, beliefs: TensorDictBase | None = None) -> TensorDict:
    """The ``[M, N]`` offline data as ``[M · N]`` transitions in TorchRL's layout, with
    ``("next", "terminated")`` false (the families never terminate; an episode's last step
    is a truncation, so TD targets bootstrap there) and, when given, the
    :func:`prefix_beliefs`.

    Example:
        >>> from iwvi.data import collect_offline_dataset
        >>> from iwvi.tasks import ViscousPendulum
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=3, num_transitions=5)
        >>> flat = peer_transitions(data)
        >>> flat.batch_size, bool(flat["next", "terminated"].any())
        (torch.Size([15]), False)
    """
    keys = (*OfflineKeys.required,)
    flat = data.select(*keys).reshape(-1).clone()
    done = flat.get(OfflineKeys.done)
    flat.set(("next", "terminated"), torch.zeros_like(done, dtype=torch.bool))
    flat.set(OfflineKeys.done, done.bool())
    if beliefs is not None:
        if beliefs.batch_size != data.batch_size:
            raise ValueError(
                f"beliefs have batch {tuple(beliefs.batch_size)}; expected the data's "
                f"{tuple(data.batch_size)}"
            )
        flat.update(beliefs.reshape(-1))
    return flat
