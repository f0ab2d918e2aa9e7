"""iwvi: offline Bayesian model-based RL with importance-weighted variational inference.

The package is organised as TorchRL components:

- :mod:`iwvi.tasks`: task families (real BAMDPs) as batched torch dynamics, TorchRL and
  gymnasium environments.
- :mod:`iwvi.data`: offline meta-RL datasets (collect, validate, save/load).

``import iwvi`` registers the gymnasium ids (``iwvi/ViscousPendulum-v0``,
``iwvi/CartpoleSwingUp-v0``).
"""

from iwvi import tasks  # noqa: F401  (registers the gymnasium ids)

__version__ = "0.1.0"
