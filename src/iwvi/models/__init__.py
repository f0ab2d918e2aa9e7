"""Model components as TensorDictModules: encoder, decoder, belief, ratio, penalty."""

from iwvi.models.bamdp import BAMDPModel, ModelConfig, aggregate_posterior_gaussian
from iwvi.models.belief import (
    BeliefUpdate,
    BeliefUpdater,
    GaussianFilterBelief,
    GridBelief,
    VariationalBelief,
)
from iwvi.models.decoder import GaussianDynamicsNet, LatentDynamicsDecoder, gaussian_log_prob
from iwvi.models.encoder import AGGREGATIONS, SetEncoder, SetEncoderNet, task_batch
from iwvi.models.nets import Affine, mlp
from iwvi.models.prior import GaussianMixture, VampPrior, mixture_log_prob

__all__ = [
    "AGGREGATIONS",
    "Affine",
    "BAMDPModel",
    "BeliefUpdate",
    "BeliefUpdater",
    "GaussianDynamicsNet",
    "GaussianFilterBelief",
    "GaussianMixture",
    "GridBelief",
    "LatentDynamicsDecoder",
    "ModelConfig",
    "SetEncoder",
    "SetEncoderNet",
    "VampPrior",
    "VariationalBelief",
    "aggregate_posterior_gaussian",
    "gaussian_log_prob",
    "mixture_log_prob",
    "mlp",
    "task_batch",
]
