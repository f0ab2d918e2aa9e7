"""SAC planning with TorchRL pieces: networks, a fused update, the planner and the objective J.

Example:
    >>> from iwvi.planning import SACConfig, SACPlanner
    >>> from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
    >>> planner = SACPlanner(TaskFamilyEnv(ViscousPendulum(), batch_size=[2]),
    ...     SACConfig(hidden=(8,), batch_size=4, warmup_transitions=4, total_transitions=8))
    >>> planner.train(progress=False)["updates"]
    4
"""

from iwvi.config.sac import WARM_START_MODES, SACConfig
from iwvi.planning.batch import SACBatch, native_bf16
from iwvi.planning.bookkeeping import ObjectiveCheck
from iwvi.planning.fused import FusedSACGradients
from iwvi.planning.modules import (
    ObservationFeatures,
    SACModules,
    action_bounds,
    make_sac_modules,
    resolve_angle_dims,
)
from iwvi.planning.objective import (
    ObjectiveEstimate,
    ObjectiveEstimator,
    paired_difference,
    stratified_tasks,
)
from iwvi.planning.protocol import Planner
from iwvi.planning.sac import SACPlanner

__all__ = [
    "WARM_START_MODES",
    "FusedSACGradients",
    "ObjectiveCheck",
    "ObjectiveEstimate",
    "ObjectiveEstimator",
    "ObservationFeatures",
    "Planner",
    "SACBatch",
    "SACConfig",
    "SACModules",
    "SACPlanner",
    "action_bounds",
    "make_sac_modules",
    "native_bf16",
    "paired_difference",
    "resolve_angle_dims",
    "stratified_tasks",
]
