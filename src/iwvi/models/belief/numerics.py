"""Shared numerics of the belief updaters: Gauss–Hermite quadrature, the diagonal-Gaussian KL
and the variational-online-Newton minimiser of the free energy F (with its CG solve)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch

__all__ = ["ZFunction", "gauss_hermite", "gaussian_kl", "minimise_free_energy"]

# Trust region of a natural-gradient step: the mean moves at most this many stds of q.
_MAX_STEP = 2.0

ZFunction = Callable[[torch.Tensor], torch.Tensor]
"""A function of ``z [..., d]`` (e.g. a negative log-likelihood or a log density)."""


def gauss_hermite(num_nodes: int, z_dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Tensor-product Gauss–Hermite rule for ``N(0, I_{z_dim})``.

    Returns ``nodes [num_nodes**z_dim, z_dim]`` and ``weights [num_nodes**z_dim]`` (sum 1);
    ``Σ w f(x)`` is exact for polynomials of degree ``< 2 num_nodes`` in each coordinate.

    Example:
        >>> x, w = gauss_hermite(3, 1)
        >>> round(float((w * x[:, 0] ** 2).sum()), 6)
        1.0
    """
    if num_nodes < 1:
        raise ValueError(f"num_nodes={num_nodes}; expected an integer >= 1")
    x, w = np.polynomial.hermite_e.hermegauss(num_nodes)
    x1 = torch.as_tensor(x, dtype=torch.float32)
    w1 = torch.as_tensor(w / w.sum(), dtype=torch.float32)
    nodes = torch.cartesian_prod(*[x1] * z_dim).reshape(-1, z_dim)
    weights = torch.cartesian_prod(*[w1] * z_dim).reshape(-1, z_dim).prod(-1)
    return nodes, weights


def gaussian_kl(
    loc: torch.Tensor, log_var: torch.Tensor, other_loc: torch.Tensor, other_log_var: torch.Tensor
) -> torch.Tensor:
    """``KL(N(loc, e^log_var) ‖ N(other_loc, e^other_log_var))`` of diagonal Gaussians.

    Example:
        >>> gaussian_kl(torch.zeros(1), torch.zeros(1), torch.ones(1), torch.zeros(1))
        tensor(0.5000)
    """
    ratio = torch.exp(log_var - other_log_var)
    mahalanobis = (loc - other_loc).square() * torch.exp(-other_log_var)
    return 0.5 * (ratio + mahalanobis - 1.0 - (log_var - other_log_var)).sum(-1)


def minimise_free_energy(
    loc: torch.Tensor,
    log_var: torch.Tensor,
    neg_log_lik: ZFunction,
    prior_loc: torch.Tensor,
    prior_log_var: torch.Tensor,
    nodes: torch.Tensor,
    weights: torch.Tensor,
    num_iters: int,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Minimises ``F(q) = E_q f + KL(q ‖ prior)`` over diagonal Gaussians from ``(loc, log_var)``.

    ``loc``, ``log_var`` are ``[*batch, d]``. Each of ``num_iters`` variational-online-Newton
    steps evaluates ``f`` (``neg_log_lik``: ``z [*batch, N, d] → [*batch, N]``) at the
    Gauss–Hermite ``nodes`` of the current candidate, which gives ``F``, ``E_q ∇f`` and
    ``E_q ∇²f`` from function values alone (Stein's identities; no autograd). The variance
    becomes ``1/σ² = 1/σ_p² + diag E_q ∇²f`` and the mean takes a Newton step with the full
    ``1/σ_p² + E_q ∇²f``; the fixed point is F's stationary point. A candidate that lowers
    ``F`` is kept and stepped from; one that does not is halved back towards the best, so
    ``F`` never increases. Safeguards: the variance curvature is floored at 0, the mean moves
    at most ``_MAX_STEP`` stds, and a Newton matrix that is not positive definite falls back
    to its diagonal. Returns the best ``(loc, log_var, F)`` evaluated (``num_iters + 1``
    evaluations, the start included).

    Example:
        >>> x, w = gauss_hermite(5, 1)
        >>> f = lambda z: 2.0 * (z - 1.0).square().sum(-1)  # likelihood N(1, 1/4)
        >>> loc, log_var, _ = minimise_free_energy(torch.zeros(1, 1), torch.zeros(1, 1), f,
        ...                                        torch.zeros(1), torch.zeros(1), x, w, 2)
        >>> round(float(loc), 4), round(float(log_var.exp()), 4)  # the exact posterior
        (0.8, 0.2)
    """
    d = loc.shape[-1]
    prior_prec = torch.exp(-prior_log_var)
    stein = nodes.unsqueeze(-1) * nodes.unsqueeze(-2) - torch.eye(d, device=nodes.device)
    best_loc, best_log_var = loc, log_var
    best_value = torch.full_like(loc[..., 0], math.inf)
    for step in range(num_iters + 1):
        std = torch.exp(0.5 * log_var)
        values = neg_log_lik(loc.unsqueeze(-2) + std.unsqueeze(-2) * nodes)
        value = (weights * values).sum(-1) + gaussian_kl(loc, log_var, prior_loc, prior_log_var)
        better = (value < best_value).unsqueeze(-1)
        best_value = torch.minimum(value, best_value)
        best_loc = torch.where(better, loc, best_loc)
        best_log_var = torch.where(better, log_var, best_log_var)
        if step == num_iters:
            break
        weighted = weights * (values - (weights * values).sum(-1, keepdim=True))
        grad = weighted @ nodes / std + prior_prec * (loc - prior_loc)
        if d == 1:
            hess = weighted @ (nodes.square() - 1.0) / std.square()
            newton = prior_prec + hess
            direction = torch.where(newton > 0, grad / newton, torch.nan)
        else:
            full = torch.einsum("...n,nij->...ij", weighted, stein)
            full = full / (std.unsqueeze(-1) * std.unsqueeze(-2))
            hess = torch.diagonal(full, dim1=-2, dim2=-1)
            direction = _newton_direction(full + torch.diag_embed(prior_prec.expand_as(grad)), grad)
        prec = prior_prec + hess.clamp_min(0.0)
        direction = torch.where(direction.isnan(), grad / prec, direction)
        new_loc = loc - direction.clamp(-_MAX_STEP * std, _MAX_STEP * std)
        loc = torch.where(better, new_loc, 0.5 * (loc + best_loc))
        log_var = torch.where(better, -torch.log(prec), 0.5 * (log_var + best_log_var))
    return best_loc, best_log_var, best_value


def _newton_direction(matrix: torch.Tensor, grad: torch.Tensor) -> torch.Tensor:
    """``matrix⁻¹ grad`` by ``d`` conjugate-gradient steps (exact for a positive definite
    ``[..., d, d]`` matrix); NaN where the matrix is found not positive definite."""
    x, r = torch.zeros_like(grad), grad
    p, rr = r, r.square().sum(-1, keepdim=True)
    ok = torch.ones_like(rr, dtype=torch.bool)
    for _ in range(grad.shape[-1]):
        mp = (matrix @ p.unsqueeze(-1)).squeeze(-1)
        pmp = (p * mp).sum(-1, keepdim=True)
        converged = rr <= 1e-30
        ok = ok & ((pmp > 0) | converged)
        alpha = torch.where(converged, 0.0, rr / pmp)
        x, r = x + alpha * p, r - alpha * mp
        rr_new = r.square().sum(-1, keepdim=True)
        p = r + torch.where(converged, 0.0, rr_new / rr) * p
        rr = rr_new
    return torch.where(ok, x, torch.nan)
