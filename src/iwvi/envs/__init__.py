"""The simulation BAMDP as a TorchRL environment, and the online-belief transform."""

from iwvi.envs.belief_transform import BeliefTransform
from iwvi.envs.simulation import SimulationBAMDPEnv, offline_state_bound

__all__ = ["BeliefTransform", "SimulationBAMDPEnv", "offline_state_bound"]
