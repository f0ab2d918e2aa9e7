"""Fits of the BAMDP model: the plain VAE (eq. 3) and the importance-weighted VAE (eq. 14)."""

from __future__ import annotations

from tensordict import TensorDictBase

from iwvi.models.bamdp import BAMDPModel
from iwvi.objectives.elbo import ELBOLoss
from iwvi.trainers.fitting import EarlyStoppedFitter, FitConfig, FitResult

__all__ = ["fit_vae"]


def fit_vae(
    model: BAMDPModel,
    train: TensorDictBase,
    valid: TensorDictBase,
    config: FitConfig | None = None,
    kl_weight: float = 1.0,
    weight_key: str = "weight",
    logger=None,
    progress: bool = True,
    name: str = "vae",
) -> FitResult:
    """Fits encoder and decoder to ``[M, N]`` offline data by the (weighted) ELBO, early stopped.

    The inputs' normalisation (when the model is configured for it) is set from ``train``
    before the first fit and kept on warm starts. Training tasks carrying a ``weight_key``
    entry are fitted with eq. (14)'s weights; the validation loss is weighted the same way
    when ``valid`` carries them.

    Example:
        >>> from iwvi.data import collect_offline_dataset, split_tasks
        >>> from iwvi.tasks import ViscousPendulum
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=6, num_transitions=20)
        >>> train, valid = split_tasks(data, 2)
        >>> model = BAMDPModel(2, 1)
        >>> res = fit_vae(model, train, valid, FitConfig(patience=2, max_epochs=5), progress=False)
        >>> res.epochs <= 5
        True
    """
    if not model.normalization_fitted:
        model.fit_normalization(train)
    loss = ELBOLoss(model, kl_weight=kl_weight, weight_key=weight_key)
    fitter = EarlyStoppedFitter(model, loss, config, name=name, logger=logger, progress=progress)
    return fitter.fit(train, valid)
