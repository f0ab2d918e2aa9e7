"""The BAMDP model: set encoder q_φ(z|D_m) and latent dynamics decoder P̂_θ(Δs|s, a, z)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from torch import nn

from iwvi.config.model import ModelConfig
from iwvi.models.decoder import GaussianDynamicsNet
from iwvi.models.encoder import SetEncoderNet
from iwvi.models.ensemble import DecoderMembers

__all__ = ["BAMDPModel", "ModelConfig", "aggregate_posterior_gaussian"]


class BAMDPModel(nn.Module):
    """Encoder and decoder together, with the keys of the offline-data layout.

    ``angle_dims`` (a task family's :attr:`~iwvi.tasks.TaskFamily.angle_dims`) are the state
    dims both networks see as ``(sin, cos)`` when ``config.angle_features`` is set.

    Example:
        >>> from iwvi.data import collect_offline_dataset
        >>> from iwvi.tasks import ViscousPendulum
        >>> data = collect_offline_dataset(ViscousPendulum(), num_tasks=3, num_transitions=20)
        >>> model = BAMDPModel(state_dim=2, action_dim=1, config=ModelConfig(z_dim=1))
        >>> loc, log_var = model.encode(data)
        >>> loc.shape
        torch.Size([3, 1])
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        config: ModelConfig | None = None,
        angle_dims: Sequence[int] = (),
    ) -> None:
        super().__init__()
        self.config = config = config or ModelConfig()
        self.state_dim, self.action_dim, self.z_dim = state_dim, action_dim, config.z_dim
        angles = tuple(angle_dims) if config.angle_features else ()
        self.encoder = SetEncoderNet(
            state_dim,
            action_dim,
            config.z_dim,
            config.encoder_hidden,
            config.aggregation,
            config.min_log_var,
            angles,
        )
        self.decoder = GaussianDynamicsNet(
            state_dim, action_dim, config.z_dim, config.decoder_hidden, config.min_log_var, angles
        )
        self.members = (
            DecoderMembers(self.decoder, config.ensemble - 1) if config.ensemble > 1 else None
        )
        """the ensemble's other ``K − 1`` decoders (``None`` for ``K = 1``)"""

    @property
    def ensemble_size(self) -> int:
        """``K``: the primary decoder and its members."""
        return 1 + (self.members.num_members if self.members is not None else 0)

    def ensemble_predictions(
        self, state: torch.Tensor, action: torch.Tensor, z: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(loc, log_var)`` of ``Δs`` ``[K, *batch, state_dim]``: the primary decoder's
        first, then each member's."""
        loc, log_var = self.decoder(state, action, z)
        if self.members is None:
            return loc.unsqueeze(0), log_var.unsqueeze(0)
        member_loc, member_log_var = self.members(self.decoder.sa_features(state, action), z)
        return torch.cat((loc[None], member_loc)), torch.cat((log_var[None], member_log_var))

    @staticmethod
    def transitions(data: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(s, a, Δs)`` of an offline dataset."""
        state = data["observation"]
        return state, data["action"], data["next", "observation"] - state

    @property
    def normalization_fitted(self) -> bool:
        """Whether :meth:`fit_normalization` has set the input statistics."""
        return bool(self.encoder.input_norm.fitted) or bool(self.decoder.input_norm.fitted)

    @torch.no_grad()
    def fit_normalization(self, data: TensorDictBase) -> None:
        """Standardises the networks' inputs with ``data``'s statistics (when configured)."""
        state, action, delta = self.transitions(data)
        if self.config.normalize_encoder_inputs:
            self.encoder.input_norm.fit(torch.cat((state, action, delta), -1))
        if self.config.normalize_decoder_inputs:
            self.decoder.input_norm.fit(torch.cat((state, action), -1))

    def encode(
        self, data: TensorDictBase, mask: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(μ_m, log σ²_m)`` of every task of an ``[M, N]`` dataset."""
        return self.encoder(*self.transitions(data), mask)


def aggregate_posterior_gaussian(
    loc: torch.Tensor, log_var: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Diagonal Gaussian closest in KL(β⁰ ‖ N) to β⁰ = (1/M) Σ_m N(loc_m, exp(log_var_m)).

    Minimising KL(β⁰ ‖ N) over Gaussians N matches moments: the mean of the mixture and its
    per-dimension variance ``mean(σ²_m + μ_m²) − mean(μ_m)²``.

    Example:
        >>> loc, log_var = aggregate_posterior_gaussian(torch.tensor([[-1.0], [1.0]]), torch.zeros(2, 1))
        >>> loc, log_var.exp()
        (tensor([0.]), tensor([2.]))
    """
    mean = loc.mean(0)
    var = (log_var.exp() + loc.square()).mean(0) - mean.square()
    return mean, var.clamp_min(torch.finfo(var.dtype).tiny).log()
