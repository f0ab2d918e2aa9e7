"""A run's offline dataset as a peer's transitions: flattened over tasks and steps, and,
for a context-conditioned peer, each state augmented with the online belief of its
episode's prefix (:func:`~iwvi.envs.branching.prefix_beliefs`: the run's online updater, the
one the planned policy runs on in the real BAMDP, after the episode's first ``t``
transitions), so a peer sees at evaluation the same augmented state it was trained on.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

from iwvi.data.validate import OfflineKeys
from iwvi.envs.branching import prefix_beliefs

__all__ = ["BELIEF_KEYS", "peer_transitions", "prefix_beliefs"]

BELIEF_KEYS = (("belief", "loc"), ("belief", "log_var"))
"""The belief entries a context-conditioned peer reads beside ``observation``."""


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
