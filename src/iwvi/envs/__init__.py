"""The learned BAMDP as a TorchRL environment, the online-belief transform, and the
simulated occupancy data of Algorithm 3, and the offline data as the planner's starts and
real transitions."""

from iwvi.envs.bamdp import DIVERGENCE_MODES, LearnedBAMDP, SimulatedReward
from iwvi.envs.belief_transform import BeliefTransform
from iwvi.envs.branching import OfflineStarts, offline_starts, offline_transitions, prefix_beliefs
from iwvi.envs.occupancy import collect_simulated_occupancy
from iwvi.envs.simulation import SimulationBAMDPEnv, offline_state_bound

__all__ = [
    "DIVERGENCE_MODES",
    "BeliefTransform",
    "LearnedBAMDP",
    "OfflineStarts",
    "SimulatedReward",
    "SimulationBAMDPEnv",
    "collect_simulated_occupancy",
    "offline_starts",
    "offline_state_bound",
    "offline_transitions",
    "prefix_beliefs",
]
