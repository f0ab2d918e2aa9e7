"""iwvi: offline Bayesian model-based RL with importance-weighted variational inference.

The package is organised as TorchRL components:

- :mod:`iwvi.tasks`: task families (real BAMDPs) as batched torch dynamics, TorchRL and
  gymnasium environments.
- :mod:`iwvi.data`: offline meta-RL datasets (collect, validate, save/load).
"""

__version__ = "0.1.0"
