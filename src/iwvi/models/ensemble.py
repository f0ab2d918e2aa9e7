"""Members of an ensemble BAMDP model: decoders of the primary decoder's shape, each fitted on
its own bootstrap of the offline transitions, stacked so that one batched pass evaluates or
fits them all (docs/concepts.md, "A model that knows where it is wrong").

The primary decoder (the one the ELBO fits with the encoder, eq. 3 or 14) stays the
dynamics of the simulation and the likelihood of the online belief; the members read its
input standardisation and angle features, the tasks' encodings ``z``, and are only asked
where they disagree (:func:`disagreement`, :func:`max_std`).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from iwvi.models.decoder import GaussianDynamicsNet, gaussian_log_prob

__all__ = ["SIGNAL_KINDS", "DecoderMembers", "EnsembleSignal", "disagreement", "max_std"]

SIGNAL_KINDS = ("disagreement", "max_std")
"""The ensemble's error signals: the spread of the members' means, and the largest predicted
standard deviation of any member (MOPO's)."""


class DecoderMembers(nn.Module):
    """``K`` one-hidden-layer Gaussian decoders stacked ``[K, ...]``: ``(features, z) →
    (loc, log_var)`` of ``Δs`` for every member in one batched pass.

    Args:
        decoder: the primary decoder, whose shape the members take (inputs are its first
            layer's: the standardised, angle-featured ``(s, a)`` and ``z``).
        members: ``K``.

    Example:
        >>> primary = GaussianDynamicsNet(2, 1, 1, hidden=8)
        >>> members = DecoderMembers(primary, 3)
        >>> loc, log_var = members(primary.sa_features(torch.zeros(5, 2), torch.zeros(5, 1)),
        ...                        torch.zeros(5, 1))
        >>> loc.shape
        torch.Size([3, 5, 2])
    """

    def __init__(self, decoder: GaussianDynamicsNet, members: int) -> None:
        super().__init__()
        if members < 1:
            raise ValueError(f"members={members}; expected >= 1")
        hidden, inputs = decoder.hidden.weight.shape
        outputs = decoder.out.weight.shape[0]
        self.min_log_var = decoder.min_log_var
        self.hidden_weight = nn.Parameter(torch.empty(members, hidden, inputs))
        self.hidden_bias = nn.Parameter(torch.empty(members, hidden))
        self.out_weight = nn.Parameter(torch.empty(members, outputs, hidden))
        self.out_bias = nn.Parameter(torch.empty(members, outputs))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Each member initialised as ``nn.Linear`` initialises its layers."""
        for weight, bias in (
            (self.hidden_weight, self.hidden_bias),
            (self.out_weight, self.out_bias),
        ):
            bound = 1 / math.sqrt(weight.shape[-1])
            with torch.no_grad():
                for k in range(weight.shape[0]):
                    nn.init.kaiming_uniform_(weight[k], a=math.sqrt(5))
                bias.uniform_(-bound, bound)

    @property
    def num_members(self) -> int:
        return self.hidden_weight.shape[0]

    def load_primary(self, decoder: GaussianDynamicsNet) -> None:
        """Every member set to ``decoder``'s weights (identical members)."""
        with torch.no_grad():
            self.hidden_weight.copy_(decoder.hidden.weight.expand_as(self.hidden_weight))
            self.hidden_bias.copy_(decoder.hidden.bias.expand_as(self.hidden_bias))
            self.out_weight.copy_(decoder.out.weight.expand_as(self.out_weight))
            self.out_bias.copy_(decoder.out.bias.expand_as(self.out_bias))

    def forward(self, features: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(loc, log_var)`` ``[K, *batch, state_dim]`` at ``features`` ``[*batch, F]`` (the
        primary's :meth:`~iwvi.models.decoder.GaussianDynamicsNet.sa_features`) and ``z``."""
        x = torch.cat((features, z), -1)
        batch = x.shape[:-1]
        flat = x.reshape(1, -1, x.shape[-1])
        pre = torch.baddbmm(
            self.hidden_bias.unsqueeze(1),
            flat.expand(self.num_members, -1, -1),
            self.hidden_weight.transpose(1, 2),
        )
        out = torch.baddbmm(
            self.out_bias.unsqueeze(1), torch.relu(pre), self.out_weight.transpose(1, 2)
        )
        loc, log_var = out.reshape(self.num_members, *batch, -1).chunk(2, -1)
        return loc, log_var.clamp_min(self.min_log_var)

    def log_prob(
        self, features: torch.Tensor, z: torch.Tensor, delta: torch.Tensor
    ) -> torch.Tensor:
        """Each member's ``log P̂_k(Δs | s, a, z)`` ``[K, *batch]``."""
        loc, log_var = self(features, z)
        return gaussian_log_prob(delta, loc, log_var)


def disagreement(loc: torch.Tensor) -> torch.Tensor:
    """``‖std_k loc_k‖₂`` over the members' means ``[K, *batch, S]`` → ``[*batch]`` (0 for
    identical members).

    Example:
        >>> disagreement(torch.tensor([[[0.0, 1.0]], [[2.0, 1.0]]])).tolist()
        [1.4142135381698608]
    """
    return loc.std(0, correction=1 if loc.shape[0] > 1 else 0).norm(dim=-1)


def max_std(log_var: torch.Tensor) -> torch.Tensor:
    """``max_k ‖σ_k‖₂`` over the members' log variances ``[K, *batch, S]`` → ``[*batch]``.

    Example:
        >>> max_std(torch.zeros(3, 1, 4)).tolist()
        [2.0]
    """
    return (0.5 * log_var).exp().norm(dim=-1).amax(0)


class EnsembleSignal(nn.Module):
    """``(s, a, z) → [*batch, 1]``: an ensemble BAMDP model's error signal at a step, the
    members' :func:`disagreement` or :func:`max_std` (wrap it in a TensorDictModule reading
    ``observation``, ``action`` and ``z``).

    Example:
        >>> from iwvi.models import BAMDPModel, ModelConfig
        >>> model = BAMDPModel(2, 1, ModelConfig(ensemble=3))
        >>> EnsembleSignal(model, "disagreement")(torch.zeros(4, 2), torch.zeros(4, 1),
        ...     torch.zeros(4, 1)).shape
        torch.Size([4, 1])
    """

    def __init__(self, model: nn.Module, kind: str) -> None:
        super().__init__()
        if kind not in SIGNAL_KINDS:
            raise ValueError(f"kind={kind!r}; expected one of {SIGNAL_KINDS}")
        self.model, self.kind = model, kind

    def forward(self, state: torch.Tensor, action: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        loc, log_var = self.model.ensemble_predictions(state, action, z)
        value = disagreement(loc) if self.kind == "disagreement" else max_std(log_var)
        return value.unsqueeze(-1)
