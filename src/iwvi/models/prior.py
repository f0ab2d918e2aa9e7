"""Mixture priors β⁰ over the task latent: a Gaussian mixture and the VampPrior.

β⁰ is the aggregate posterior ``(1/M) Σ_m q_φ(z | D_m)`` (docs/concepts.md, "Belief updates").
Its single-Gaussian
fit (:func:`~iwvi.models.aggregate_posterior_gaussian`) is the default; for many tasks the
paper proposes the VampPrior (Tomczak & Welling, 2018): ``β⁰_K(z) = (1/K) Σ_k q_φ(z | u_k)``
with ``K << M`` learned pseudo-input sets ``u_k`` passed through the frozen encoder.
:func:`~iwvi.trainers.fit_vamp_prior` fits one; :class:`GaussianMixture` holds the result
(and the exact ``M``-component aggregate posterior).
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torch import nn

from iwvi.models.decoder import gaussian_log_prob
from iwvi.models.encoder import SetEncoderNet

__all__ = ["GaussianMixture", "VampPrior", "mixture_log_prob"]


def mixture_log_prob(
    z: torch.Tensor,
    loc: torch.Tensor,
    log_var: torch.Tensor,
    log_weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """``log Σ_k w_k N(z; loc_k, diag e^log_var_k)`` for ``z [..., d]``, components ``[K, d]``.

    ``log_weights [K]`` (normalised) defaults to uniform ``-log K``.

    Example:
        >>> z = torch.zeros(1, 1)
        >>> float(mixture_log_prob(z, torch.zeros(2, 1), torch.zeros(2, 1)))  # = log N(0; 0, 1)
        -0.9189385175704956
    """
    log_comp = gaussian_log_prob(z.unsqueeze(-2), loc, log_var)  # [..., K]
    if log_weights is None:
        return torch.logsumexp(log_comp, -1) - math.log(loc.shape[0])
    return torch.logsumexp(log_comp + log_weights, -1)


class GaussianMixture(nn.Module):
    """A fixed mixture of diagonal Gaussians (buffers ``loc``, ``log_var`` ``[K, d]``,
    ``log_weights [K]``, uniform by default): a prior density for :class:`~iwvi.models.GridBelief`.

    Example:
        >>> mix = GaussianMixture(torch.tensor([[-1.0], [1.0]]), torch.zeros(2, 1))
        >>> loc, log_var = mix.moments()
        >>> loc, log_var.exp()
        (tensor([0.]), tensor([2.]))
        >>> mix(torch.zeros(3, 1)).shape
        torch.Size([3])
    """

    def __init__(
        self, loc: torch.Tensor, log_var: torch.Tensor, log_weights: torch.Tensor | None = None
    ) -> None:
        super().__init__()
        if loc.dim() != 2 or log_var.shape != loc.shape:
            raise ValueError(
                f"loc {tuple(loc.shape)} and log_var {tuple(log_var.shape)}: expected both [K, d]"
            )
        if log_weights is None:
            log_weights = torch.full_like(loc[:, 0], -math.log(loc.shape[0]))
        if log_weights.shape != loc.shape[:1]:
            raise ValueError(f"log_weights {tuple(log_weights.shape)}; expected ({loc.shape[0]},)")
        self.register_buffer("loc", loc.detach().clone())
        self.register_buffer("log_var", log_var.detach().clone())
        self.register_buffer("log_weights", torch.log_softmax(log_weights.detach(), 0))

    @property
    def num_components(self) -> int:
        return self.loc.shape[0]

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        """The log density at ``z [..., d]``, ``[...]``."""
        return mixture_log_prob(z, self.loc, self.log_var, self.log_weights)

    def moments(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(loc, log_var)`` of the moment-matched diagonal Gaussian (the minimiser of
        ``KL(mixture ‖ N)``): the prior of beliefs that need a Gaussian one."""
        w = self.log_weights.exp().unsqueeze(-1)
        mean = (w * self.loc).sum(0)
        var = (w * (self.log_var.exp() + self.loc.square())).sum(0) - mean.square()
        return mean, var.clamp_min(torch.finfo(var.dtype).tiny).log()

    def state(self) -> dict[str, torch.Tensor]:
        """The constructor's arguments, for checkpoints: ``GaussianMixture(**mix.state())``."""
        return {"loc": self.loc, "log_var": self.log_var, "log_weights": self.log_weights}


class VampPrior(nn.Module):
    """``β⁰_K(z) = (1/K) Σ_k q_φ(z | u_k)``: ``K`` learned pseudo-input sets through the encoder.

    Each ``u_k`` is a set of ``P`` transitions ``(s, a, Δs)`` in the encoder's input space,
    parametrised in its standardised coordinates (``pseudo_inputs [K, P, 2 state_dim +
    action_dim]``, the only parameter); the encoder should be frozen while they are fitted
    (:func:`~iwvi.trainers.fit_vamp_prior` does so).

    Example:
        >>> enc = SetEncoderNet(2, 1, 1)
        >>> prior = VampPrior(enc, torch.randn(4, 10, 5), state_dim=2)
        >>> prior(torch.zeros(3, 1)).shape, prior.mixture().num_components
        (torch.Size([3]), 4)
    """

    def __init__(self, encoder: SetEncoderNet, pseudo_inputs: torch.Tensor, state_dim: int) -> None:
        super().__init__()
        if pseudo_inputs.dim() != 3 or pseudo_inputs.shape[-1] <= 2 * state_dim:
            raise ValueError(
                f"pseudo_inputs {tuple(pseudo_inputs.shape)}; expected [K, P, 2 state_dim + "
                f"action_dim] with state_dim={state_dim}"
            )
        self.encoder, self.state_dim = encoder, state_dim
        self.pseudo_inputs = nn.Parameter(pseudo_inputs.detach().clone())

    @classmethod
    def from_data(
        cls,
        encoder: SetEncoderNet,
        data: TensorDictBase,
        num_components: int,
        set_size: int | None = None,
        generator: torch.Generator | None = None,
        task_loc: torch.Tensor | None = None,
    ) -> VampPrior:
        """Pseudo-inputs initialised as random subsets of ``set_size`` transitions (default:
        all ``N``) of ``num_components`` tasks of an offline ``[M, N]`` dataset: random tasks,
        or, given their encodings ``task_loc [M, d]``, tasks spread over the encodings
        (greedy farthest-point selection from a random first task), so that no region of the
        aggregate posterior starts far from every component."""
        state = data["observation"]
        x = torch.cat((state, data["action"], data["next", "observation"] - state), -1)
        num_tasks, num_transitions = x.shape[:2]
        set_size = set_size or num_transitions
        if task_loc is None or num_components > num_tasks:
            tasks = _sample_indices(num_tasks, num_components, generator)
        else:
            tasks = _farthest_points(task_loc, num_components, generator)
        steps = torch.stack(
            [_sample_indices(num_transitions, set_size, generator) for _ in range(num_components)]
        )
        x = x[tasks.unsqueeze(-1).to(x.device), steps.to(x.device)]  # [K, P, in_dim]
        norm = encoder.input_norm
        return cls(encoder, (x - norm.loc) / norm.scale, state.shape[-1])

    def components(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(loc, log_var) [K, z_dim]`` of ``q_φ(z | u_k)``."""
        norm, s_dim = self.encoder.input_norm, self.state_dim
        x = norm.loc + norm.scale * self.pseudo_inputs
        return self.encoder(x[..., :s_dim], x[..., s_dim:-s_dim], x[..., -s_dim:])

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        """The log density at ``z [..., d]``, ``[...]`` (differentiable in the pseudo-inputs)."""
        return mixture_log_prob(z, *self.components())

    @torch.no_grad()
    def mixture(self) -> GaussianMixture:
        """The current components as a fixed :class:`GaussianMixture`."""
        return GaussianMixture(*self.components())


def _farthest_points(points: torch.Tensor, k: int, generator: torch.Generator | None):
    """``k`` row indices of ``points [n, d]``: a random one, then each the farthest from those
    chosen (standardised coordinates)."""
    x = (points - points.mean(0)) / points.std(0).clamp_min(1e-12)
    chosen = [int(torch.randint(len(x), (), generator=generator))]
    distance = (x - x[chosen[0]]).square().sum(-1)
    for _ in range(k - 1):
        chosen.append(int(distance.argmax()))
        distance = torch.minimum(distance, (x - x[chosen[-1]]).square().sum(-1))
    return torch.tensor(chosen)


def _sample_indices(n: int, k: int, generator: torch.Generator | None) -> torch.Tensor:
    """``k`` indices in ``[0, n)``: without replacement when ``k <= n``."""
    if k <= n:
        return torch.randperm(n, generator=generator)[:k]
    return torch.randint(n, (k,), generator=generator)
