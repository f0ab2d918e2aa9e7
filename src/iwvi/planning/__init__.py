"""SAC planning with TorchRL pieces: networks, a fused update and the planner.

Example:
    >>> from iwvi.planning import SACConfig, SACPlanner
    >>> from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
    >>> planner = SACPlanner(TaskFamilyEnv(ViscousPendulum(), batch_size=[2]),
    ...     SACConfig(hidden=(8,), batch_size=4, warmup_transitions=4, total_transitions=8))
    >>> planner.train(progress=False)["updates"]
    4
"""

from iwvi.planning.config import SACConfig
from iwvi.planning.fused import FusedSACGradients, SACBatch, native_bf16
from iwvi.planning.modules import SACModules, action_bounds, make_sac_modules
from iwvi.planning.sac import SACPlanner

__all__ = [
    "FusedSACGradients",
    "SACBatch",
    "SACConfig",
    "SACModules",
    "SACPlanner",
    "action_bounds",
    "make_sac_modules",
    "native_bf16",
]
