"""One typed configuration for a run: every hyperparameter with the paper's value as default.

Every config class lives here (fits, model, SAC, the run's sections, the run) with the
Hydra schema (:mod:`iwvi.config.hydra`); the YAML files under ``recipes/config`` are views of
these dataclasses, so a typo or a wrong type in an override fails before any work starts.
The package imports nothing else of iwvi but :mod:`iwvi.utils`, so every layer can read it.

Example:
    >>> from iwvi.config import RunConfig
    >>> config = RunConfig()
    >>> config.gamma, config.model.z_dim, config.preset
    (0.99, 1, 'default')
"""

from iwvi.config.fit import FIT_KEEP, VAMP_FIT, FitConfig
from iwvi.config.model import AGGREGATIONS, ModelConfig
from iwvi.config.peer import (
    PEER_ALGOS,
    PEER_CONTEXTS,
    CQLSettings,
    IQLSettings,
    PeerConfig,
    PeerRunConfig,
    TD3BCSettings,
)
from iwvi.config.run import PRESETS, PolicyEvaluationRunConfig, RunConfig, eval_kwargs, task_family
from iwvi.config.sac import WARM_START_MODES, SACConfig
from iwvi.config.sections import (
    JOINT_STOPS,
    MM_TESTS,
    BeliefConfig,
    BoundsConfig,
    DataConfig,
    EvalConfig,
    JointConfig,
    LoggerConfig,
    ObjectiveConfig,
    PenaltyConfig,
    PredictionConfig,
    RatioConfig,
)
from iwvi.config.sim import SIM_STARTS, SimConfig

__all__ = [
    "AGGREGATIONS",
    "FIT_KEEP",
    "JOINT_STOPS",
    "MM_TESTS",
    "PEER_ALGOS",
    "PEER_CONTEXTS",
    "PRESETS",
    "SIM_STARTS",
    "VAMP_FIT",
    "WARM_START_MODES",
    "BeliefConfig",
    "BoundsConfig",
    "CQLSettings",
    "DataConfig",
    "EvalConfig",
    "FitConfig",
    "IQLSettings",
    "JointConfig",
    "LoggerConfig",
    "ModelConfig",
    "ObjectiveConfig",
    "PeerConfig",
    "PeerRunConfig",
    "PenaltyConfig",
    "PolicyEvaluationRunConfig",
    "PredictionConfig",
    "RatioConfig",
    "RunConfig",
    "SACConfig",
    "SimConfig",
    "TD3BCSettings",
    "eval_kwargs",
    "task_family",
]
