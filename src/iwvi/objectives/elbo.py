"""The (importance-weighted) ELBO of eqs. (3) and (14) as a TorchRL loss module."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from iwvi.models.bamdp import BAMDPModel
from iwvi.models.decoder import gaussian_log_prob

__all__ = ["ELBOLoss", "gaussian_kl_to_standard"]


def gaussian_kl_to_standard(loc: torch.Tensor, log_var: torch.Tensor) -> torch.Tensor:
    """KL(N(loc, e^log_var) ‖ N(0, I)), summed over the last dim."""
    return 0.5 * (log_var.exp() + loc.square() - 1.0 - log_var).sum(-1)


class ELBOLoss(LossModule):
    """Negative ELBO per task, averaged over tasks (eq. 3; with weights, eq. 14's sum form).

    For each task ``m`` one reparameterised ``z ~ q_φ(·|D_m)`` is shared by its ``N``
    transitions::

        loss_m = -Σ_n w_{m,n} log P̂_θ(Δs_n | s_n, a_n, z) + ν KL(q_m ‖ N(0, I))

    ``w`` is read from ``weight_key`` when the input has it (``ŵ^α`` for importance-weighted
    VI, frozen), and is 1 otherwise. A bool ``mask_key`` entry, when present, drops padded
    transitions from both the encoder and the sum.

    Args:
        model: the :class:`~iwvi.models.BAMDPModel` being fitted.
        kl_weight: ν (the paper: 1).
        weight_key: optional ``[M, N]`` entry of the input: per-transition weights.
        mask_key: optional ``[M, N]`` entry of the input: which transitions count.

    Returns a TensorDict with ``loss_elbo`` (to minimise), ``nll`` (mean per-transition
    negative log-likelihood, unweighted) and ``kl`` (mean per task).

    Example:
        >>> from iwvi.data import collect_offline_dataset
        >>> from iwvi.tasks import ViscousPendulum
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=4, num_transitions=10)
        >>> loss = ELBOLoss(BAMDPModel(2, 1))
        >>> sorted(loss(data).keys())
        ['kl', 'loss_elbo', 'nll']
    """

    @dataclass
    class _AcceptedKeys:
        weight: NestedKey = "weight"
        mask: NestedKey = "mask"

    default_keys = _AcceptedKeys

    def __init__(
        self,
        model: BAMDPModel,
        kl_weight: float = 1.0,
        weight_key: NestedKey = "weight",
        mask_key: NestedKey = "mask",
    ) -> None:
        super().__init__()
        if kl_weight < 0:
            raise ValueError(f"kl_weight={kl_weight}; expected >= 0")
        self.model = model
        self.kl_weight = kl_weight
        self.set_keys(weight=weight_key, mask=mask_key)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        mask = tensordict.get(self.tensor_keys.mask, None)
        state, action, delta = self.model.transitions(tensordict)
        z_loc, z_log_var = self.model.encoder(state, action, delta, mask)
        z = z_loc + torch.randn_like(z_loc) * (0.5 * z_log_var).exp()
        loc, log_var = self.model.decoder(
            state, action, z.unsqueeze(-2).expand(*state.shape[:-1], -1)
        )
        log_lik = gaussian_log_prob(delta, loc, log_var)
        weight = tensordict.get(self.tensor_keys.weight, None)
        weighted = log_lik if weight is None else log_lik * weight
        if mask is not None:
            weighted = weighted * mask
            log_lik = log_lik * mask
            count = mask.sum().clamp_min(1)
        else:
            count = log_lik.numel()
        kl = gaussian_kl_to_standard(z_loc, z_log_var)
        loss = (-weighted.sum(-1) + self.kl_weight * kl).mean()
        return TensorDict(
            loss_elbo=loss,
            nll=(-log_lik.sum() / count).detach(),
            kl=kl.mean().detach(),
        )
