"""The learned BAMDP as a TorchRL environment, the online-belief transform, and the
simulated occupancy data of Algorithm 3."""

from iwvi.envs.bamdp import DIVERGENCE_MODES, LearnedBAMDP, SimulatedReward
from iwvi.envs.belief_transform import BeliefTransform
from iwvi.envs.occupancy import collect_simulated_occupancy
from iwvi.envs.simulation import SimulationBAMDPEnv, offline_state_bound

__all__ = [
    "DIVERGENCE_MODES",
    "BeliefTransform",
    "LearnedBAMDP",
    "SimulatedReward",
    "SimulationBAMDPEnv",
    "collect_simulated_occupancy",
    "offline_state_bound",
]
