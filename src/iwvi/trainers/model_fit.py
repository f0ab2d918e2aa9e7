"""Fits of the BAMDP model: the plain VAE (eq. 3), the importance-weighted VAE (eq. 14), and the
refits of an ensemble's members on their bootstraps."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from iwvi.models.bamdp import BAMDPModel
from iwvi.objectives.elbo import ELBOLoss
from iwvi.trainers.fitting import EarlyStoppedFitter, FitConfig, FitResult

__all__ = ["fit_members", "fit_vae"]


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


def fit_members(
    model: BAMDPModel,
    train: TensorDictBase,
    task_loc: torch.Tensor,
    steps: int,
    seed: int,
    weight_key: str = "weight",
    batch_size: int = 512,
    lr: float = 1e-3,
) -> dict[str, float]:
    """Refits the ensemble's members (``model.members``) to ``[M, N]`` training data by
    maximum likelihood of ``Δs`` with the tasks' encodings ``z = μ_m`` (``task_loc``
    ``[M, z_dim]``, fixed) and the primary decoder's input features: all members in one
    batched pass, each transition weighted by its member's bootstrap count (Poisson(1), the
    online bootstrap) times eq. (14)'s weight when ``train`` carries ``weight_key``. The
    members continue from their current weights; ``steps`` Adam steps on minibatches of
    ``batch_size``, drawn from a generator seeded with ``seed`` (the global stream is left
    alone).

    Returns the members' mean NLL on ``train`` before and after (``nll_before``,
    ``nll_after``), unweighted.

    Example:
        >>> from iwvi.data import collect_offline_dataset
        >>> from iwvi.models import ModelConfig
        >>> from iwvi.tasks import ViscousPendulum
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=3, num_transitions=40)
        >>> model = BAMDPModel(2, 1, ModelConfig(ensemble=3))
        >>> fit = fit_members(model, data, torch.zeros(3, 1), steps=200, seed=0)
        >>> fit["nll_after"] < fit["nll_before"]
        True
    """
    members = model.members
    if members is None:
        raise ValueError("model.members is None: the model has one decoder (model.ensemble=1)")
    state, action, delta = model.transitions(train)
    z = task_loc.unsqueeze(1).expand(*train.batch_size, -1)
    with torch.no_grad():
        features = model.decoder.sa_features(state, action).reshape(-1, model.decoder.sa_dim)
    z, delta = z.reshape(-1, z.shape[-1]).detach(), delta.reshape(-1, delta.shape[-1])
    count = features.shape[0]
    device = features.device
    generator = torch.Generator(device=device).manual_seed(seed)
    weight = torch.poisson(
        torch.ones(members.num_members, count, device=device), generator=generator
    )
    if weight_key in train.keys():
        weight = weight * train.get(weight_key).reshape(1, count).detach()

    def nll() -> float:
        with torch.no_grad():
            return float(-members.log_prob(features, z, delta).mean())

    before = nll()
    optimizer = torch.optim.Adam(members.parameters(), lr=lr)
    size = min(batch_size, count)
    for _ in range(steps):
        index = torch.randint(count, (size,), generator=generator, device=device)
        log_prob = members.log_prob(features[index], z[index], delta[index])
        loss = -(weight[:, index] * log_prob).mean(1).sum()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    return {"nll_before": before, "nll_after": nll(), "members": members.num_members}
