"""Offline-RL peers on a run's own data: TD3+BC, IQL, CQL and behaviour cloning, written
with TorchRL's objectives, each context-free or conditioned on the run's online belief.

Example:
    >>> from iwvi.peers import PeerLearner, make_peer_nets, peer_transitions, prefix_beliefs
"""

from iwvi.peers.data import BELIEF_KEYS, peer_transitions, prefix_beliefs
from iwvi.peers.learners import PeerLearner
from iwvi.peers.nets import PeerNets, StandardizedInputs, make_peer_nets

__all__ = [
    "BELIEF_KEYS",
    "PeerLearner",
    "PeerNets",
    "StandardizedInputs",
    "make_peer_nets",
    "peer_transitions",
    "prefix_beliefs",
]
