"""MuJoCo models as task families (needs the ``mujoco`` extra: ``pip install iwvi[mujoco]``).

Example:
    >>> from iwvi.tasks.mujoco import HalfCheetahMassDamping
    >>> HalfCheetahMassDamping().params
    LogUniform(mass_scale=[0.5, 2], damping_scale=[0.5, 2])
"""

from iwvi.tasks.mujoco.family import FIELDS, FieldScale, MujocoFamily, gymnasium_model
from iwvi.tasks.mujoco.halfcheetah import HalfCheetahMassDamping

__all__ = ["FIELDS", "FieldScale", "HalfCheetahMassDamping", "MujocoFamily", "gymnasium_model"]
