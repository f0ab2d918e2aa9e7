"""The online belief over the task latent ``z`` (the augmented state of the BAMDP, SPEC §4).

After ``t`` steps of an episode the belief is the diagonal Gaussian ``q_b`` minimising

    F(q) = -E_{z~q} Σ_{k<t} log P̂(Δs_k | s_k, a_k, z) + KL(q ‖ prior),

with ``P̂`` the frozen decoder (:class:`~iwvi.models.GaussianDynamicsNet`). At ``t = 0`` it
is the prior. Every updater keeps all per-environment state in a TensorDict (``"loc"``,
``"log_var"`` and whatever the method needs), so partial resets, replay and checkpoints need
no special case:

- :class:`GridBelief` (default): exact log-posterior on a fixed grid over ``z``, one decoder
  evaluation per grid point per step, fitted by the reverse-KL Gaussian (F's minimiser);
  ``z_dim <= 3``.
- :class:`VariationalBelief`: F itself over a history buffer, a few natural-gradient steps
  per transition, warm-started; any ``z_dim``.
- :class:`GaussianFilterBelief`: one variational step per transition on the last transition
  only, with the previous belief as prior (streaming VI, O(B) decoder calls); any ``z_dim``.
- :class:`BruteForceBelief`: the authors' way (fresh multi-start Adam on F at every step),
  for tests and benchmarks.

:class:`BeliefUpdate` wraps any of them as a TensorDictModule.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable, Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase, is_tensor_collection
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Composite, Unbounded

from iwvi.models.decoder import GaussianDynamicsNet, LatentDynamicsDecoder, gaussian_log_prob

__all__ = [
    "MAX_GRID_Z_DIM",
    "BeliefUpdate",
    "BeliefUpdater",
    "BruteForceBelief",
    "GaussianFilterBelief",
    "GridBelief",
    "VariationalBelief",
    "gauss_hermite",
    "gaussian_kl",
    "minimise_free_energy",
]

MAX_GRID_Z_DIM = 3
# Trust region of a natural-gradient step: the mean moves at most this many stds of q.
_MAX_STEP = 2.0
# Catmull–Rom cubic: weights of the points (i-1, i, i+1, i+2) are (t³, t², t, 1) @ this.
_CATMULL_ROM = (
    (-0.5, 1.5, -1.5, 0.5),
    (1.0, -2.5, 2.0, -0.5),
    (-0.5, 0.0, 0.5, 0.0),
    (0.0, 1.0, 0.0, 0.0),
)

Batch = int | Sequence[int] | torch.Size
ZFunction = Callable[[torch.Tensor], torch.Tensor]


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


def _as_net(decoder: GaussianDynamicsNet | LatentDynamicsDecoder) -> GaussianDynamicsNet:
    if isinstance(decoder, LatentDynamicsDecoder):
        decoder = decoder.net
    if not isinstance(decoder, GaussianDynamicsNet):
        raise TypeError(f"decoder must be a GaussianDynamicsNet; got {type(decoder).__name__}")
    return decoder


def _as_size(batch_size: Batch) -> torch.Size:
    return torch.Size([batch_size]) if isinstance(batch_size, int) else torch.Size(batch_size)


def _spec_like(td: TensorDictBase) -> Composite:
    specs = {
        key: _spec_like(value)
        if is_tensor_collection(value)
        else Unbounded(shape=value.shape, dtype=value.dtype, device=value.device)
        for key, value in td.items()
    }
    return Composite(specs, shape=td.batch_size, device=td.device)


class BeliefUpdater(nn.Module, abc.ABC):
    """Base class: the decoder, the Gaussian prior (buffers) and the belief-state protocol.

    Subclasses implement :meth:`_update` on a flat batch and may add per-env state through
    :meth:`_extra_state`. :meth:`update` flattens any batch shape and runs without autograd;
    the large ``[envs, points, ..., hidden]`` intermediates are computed in blocks of envs of
    at most ``block_elements`` elements, so that they stay in cache.

    Args:
        decoder: the frozen decoder (a :class:`GaussianDynamicsNet` or the
            :class:`LatentDynamicsDecoder` wrapping one).
        prior_loc: mean of the prior ``N(loc, diag e^log_var)``, shape ``[z_dim]``; 0 by
            default.
        prior_log_var: its log variance, shape ``[z_dim]``; 0 (unit variance) by default.
        block_elements: size of a block of envs, in elements of its largest intermediate.
    """

    def __init__(
        self,
        decoder: GaussianDynamicsNet | LatentDynamicsDecoder,
        prior_loc: torch.Tensor | Sequence[float] | None = None,
        prior_log_var: torch.Tensor | Sequence[float] | None = None,
        block_elements: int = 2**19,
    ) -> None:
        super().__init__()
        decoder = _as_net(decoder)
        if block_elements < 1:
            raise ValueError(f"block_elements={block_elements}; expected an integer >= 1")
        self.decoder = decoder
        self.block_elements = block_elements
        zeros = torch.zeros(decoder.z_dim)
        self.register_buffer("prior_loc", self._check_prior("loc", prior_loc, zeros))
        self.register_buffer("prior_log_var", self._check_prior("log_var", prior_log_var, zeros))

    @property
    def z_dim(self) -> int:
        return self.decoder.z_dim

    @torch.no_grad()
    def set_prior(
        self, loc: torch.Tensor | Sequence[float], log_var: torch.Tensor | Sequence[float]
    ) -> None:
        """Replaces the prior (e.g. a refitted β⁰ Gaussian); beliefs must be re-initialised."""
        self.prior_loc.copy_(self._check_prior("loc", loc))
        self.prior_log_var.copy_(self._check_prior("log_var", log_var))

    def _check_prior(self, name: str, value, default: torch.Tensor | None = None) -> torch.Tensor:
        value = default if value is None else torch.as_tensor(value, dtype=torch.float32)
        if value.shape != (self.decoder.z_dim,):
            raise ValueError(
                f"prior_{name} has shape {tuple(value.shape)}; expected ({self.decoder.z_dim},)"
            )
        return value.clone()

    def init_state(self, batch_size: Batch) -> TensorDict:
        """The belief at ``t = 0`` (the prior) for ``batch_size`` envs."""
        batch_size = _as_size(batch_size)
        shape = (*batch_size, self.z_dim)
        return TensorDict(
            loc=self.prior_loc.expand(shape).clone(),
            log_var=self.prior_log_var.expand(shape).clone(),
            **self._extra_state(batch_size),
            batch_size=batch_size,
            device=self.prior_loc.device,
        )

    def state_spec(self, batch_size: Batch) -> Composite:
        """A :class:`~torchrl.data.Composite` of ``Unbounded`` leaves like :meth:`init_state`."""
        return _spec_like(self.init_state(batch_size))

    @torch.no_grad()
    def update(
        self,
        belief: TensorDictBase,
        state: torch.Tensor,
        action: torch.Tensor,
        next_state: torch.Tensor,
    ) -> TensorDict:
        """The belief after one transition per env (a new TensorDict; ``belief`` is untouched).

        ``state``, ``action``, ``next_state`` have shape ``[*belief.batch_size, dim]``.
        """
        batch_size = belief.batch_size
        flat = belief.reshape(-1)
        delta = (next_state - state).reshape(-1, state.shape[-1])
        state, action = state.reshape(-1, state.shape[-1]), action.reshape(-1, action.shape[-1])
        return self._update(flat, state, action, delta).reshape(batch_size)

    def _extra_state(self, batch_size: torch.Size) -> dict[str, torch.Tensor | TensorDict]:
        """Per-env state beyond ``loc``/``log_var`` at ``t = 0``."""
        return {}

    def _set_quadrature(self, num_nodes: int, min_nodes: int = 2) -> None:
        """Registers the Gauss–Hermite ``nodes``/``weights`` buffers (``num_nodes`` per dim)."""
        if num_nodes < min_nodes:
            raise ValueError(f"num_nodes={num_nodes}; expected an integer >= {min_nodes}")
        nodes, weights = gauss_hermite(num_nodes, self.z_dim)
        self.register_buffer("nodes", nodes, persistent=False)
        self.register_buffer("weights", weights, persistent=False)

    def _in_blocks(self, fn: Callable, elements_per_env: int, *args):
        """``fn(*args)`` over blocks of envs of at most ``block_elements`` intermediate elements.

        ``args`` are tensors or tensordicts with the envs along dim 0; results are concatenated.
        """
        block = max(1, self.block_elements // elements_per_env)
        if block >= len(args[0]):
            return fn(*args)
        return torch.cat(
            [fn(*chunk) for chunk in zip(*(a.split(block) for a in args), strict=True)]
        )

    @abc.abstractmethod
    def _update(
        self, belief: TensorDictBase, state: torch.Tensor, action: torch.Tensor, delta: torch.Tensor
    ) -> TensorDict:
        """:meth:`update` on a flat batch ``[b]`` with ``delta = next_state - state``."""


class GridBelief(BeliefUpdater):
    """Exact posterior on a fixed grid over ``z``, turned into a Gaussian at every step.

    The state holds ``"log_lik" [B, G]``, the log-likelihood of the episode so far at each
    of the ``G = grid_size**z_dim`` grid points (shifted so its maximum is 0). A step adds one
    decoder log-likelihood per grid point: the decoder's first layer is split into its
    ``(s, a)`` part (once per env) and its ``z`` part (once per grid point).

    The Gaussian is either

    - ``fit="reverse_kl"`` (default): the minimiser of ``E_q[-log posterior] - H(q)``, i.e.
      of F with the grid log-likelihood interpolated by Catmull–Rom cubics (exact for a
      locally quadratic log-likelihood, so posteriors narrower than a grid cell stay
      resolved); ``fit_iters`` natural-gradient steps per transition from both the previous
      belief and the moment-matched Gaussian, keeping the lower F; or
    - ``fit="moments"``: mean and variance of the normalised grid posterior (variance floored
      at ``spacing²/12``; biased once the posterior is narrower than a cell).

    Args:
        decoder: see :class:`BeliefUpdater`.
        prior_loc: see :class:`BeliefUpdater`.
        prior_log_var: see :class:`BeliefUpdater`.
        block_elements: see :class:`BeliefUpdater`.
        grid_size: points per dimension (default 64, 16, 8 for ``z_dim`` 1, 2, 3).
        span: the grid covers ``prior_loc ± span · prior_std`` unless ``bounds`` is given.
        bounds: ``(low, high)`` per dimension, a fixed user range.
        fit: ``"reverse_kl"`` or ``"moments"``.
        fit_iters: natural-gradient steps per transition of the reverse-KL fit.
        fit_nodes: Gauss–Hermite nodes per dimension of the reverse-KL fit (default: 5 for
            ``z_dim`` 1, else 3, which fits a 16² grid 1.7× faster than 5 for a 1.6× larger
            excess F on cartpole).
        prior_density: any prior log-density ``z [..., d] → [...]`` (e.g. a
            :class:`~iwvi.models.GaussianMixture` β⁰), evaluated once on the grid. The grid
            posterior and F then use it exactly; the Gaussian ``(prior_loc, prior_log_var)``
            (e.g. its moment-matched Gaussian) places the grid and is the belief at ``t = 0``.
            None (default): the Gaussian is the prior.

    The belief cannot leave the grid's box; :meth:`set_prior` moves a prior-relative grid
    (and keeps ``prior_density``).

    Example:
        >>> net = GaussianDynamicsNet(2, 1, 1)
        >>> updater = GridBelief(net, grid_size=32)
        >>> belief = updater.init_state(4)
        >>> s, a = torch.zeros(4, 2), torch.zeros(4, 1)
        >>> belief = updater.update(belief, s, a, s + 0.1)
        >>> belief["loc"].shape, belief["log_lik"].shape
        (torch.Size([4, 1]), torch.Size([4, 32]))
    """

    def __init__(
        self,
        decoder: GaussianDynamicsNet | LatentDynamicsDecoder,
        prior_loc: torch.Tensor | Sequence[float] | None = None,
        prior_log_var: torch.Tensor | Sequence[float] | None = None,
        grid_size: int | None = None,
        span: float = 4.0,
        bounds: tuple[Sequence[float], Sequence[float]] | None = None,
        fit: str = "reverse_kl",
        fit_iters: int = 2,
        fit_nodes: int | None = None,
        block_elements: int = 2**19,
        prior_density: ZFunction | None = None,
    ) -> None:
        z_dim = _as_net(decoder).z_dim
        if z_dim > MAX_GRID_Z_DIM:
            raise ValueError(
                f"z_dim={z_dim} is too large for GridBelief (grid_size**z_dim points); it "
                f"supports z_dim <= {MAX_GRID_Z_DIM}: use VariationalBelief or GaussianFilterBelief"
            )
        grid_size = {1: 64, 2: 16, 3: 8}[z_dim] if grid_size is None else grid_size
        if not (isinstance(grid_size, int) and grid_size >= 2):
            raise ValueError(f"grid_size={grid_size!r}; expected an integer >= 2 points per dim")
        if not span > 0:
            raise ValueError(f"span={span}; expected a positive number of prior stds")
        if fit not in ("reverse_kl", "moments"):
            raise ValueError(f"fit={fit!r}; expected 'reverse_kl' or 'moments'")
        if fit_iters < 1:
            raise ValueError(f"fit_iters={fit_iters}; expected an integer >= 1")
        self.grid_size, self.span, self.fit, self.fit_iters = grid_size, span, fit, fit_iters
        self.bounds = None
        if bounds is not None:
            low, high = (torch.as_tensor(b, dtype=torch.float32).reshape(-1) for b in bounds)
            if low.shape != (z_dim,) or high.shape != (z_dim,) or not bool((high > low).all()):
                raise ValueError(
                    f"bounds={bounds}; expected (low, high) of {z_dim} values, low < high"
                )
            self.bounds = (low, high)
        super().__init__(decoder, prior_loc, prior_log_var, block_elements)
        self.register_buffer("grid", torch.zeros(grid_size**z_dim, z_dim))
        self.register_buffer("grid_low", torch.zeros(z_dim))
        self.register_buffer("grid_step", torch.ones(z_dim))
        self.prior_density = prior_density
        # prior_density − the Gaussian prior's log density on the grid; None: no density
        self.register_buffer("log_prior_excess", None, persistent=False)
        self._set_quadrature(fit_nodes or (5 if z_dim == 1 else 3))
        self.register_buffer("_stencil", torch.arange(-1, 3), persistent=False)
        self.register_buffer("_basis", torch.tensor(_CATMULL_ROM), persistent=False)
        self._place_grid()

    @property
    def num_points(self) -> int:
        return self.grid.shape[0]

    @torch.no_grad()
    def set_prior(
        self, loc: torch.Tensor | Sequence[float], log_var: torch.Tensor | Sequence[float]
    ) -> None:
        super().set_prior(loc, log_var)
        self._place_grid()

    def _place_grid(self) -> None:
        if self.bounds is None:
            half = self.span * torch.exp(0.5 * self.prior_log_var)
            low, high = self.prior_loc - half, self.prior_loc + half
        else:
            low, high = (b.to(self.prior_loc) for b in self.bounds)
        axes = [torch.linspace(lo, hi, self.grid_size) for lo, hi in zip(low, high, strict=True)]
        self.grid.copy_(torch.cartesian_prod(*axes).reshape(-1, self.z_dim))
        self.grid_low.copy_(low)
        self.grid_step.copy_((high - low) / (self.grid_size - 1))
        if self.prior_density is not None:
            self.log_prior_excess = self.prior_density(self.grid) - self._log_gaussian_prior()

    def _extra_state(self, batch_size: torch.Size) -> dict[str, torch.Tensor]:
        return {"log_lik": self.prior_loc.new_zeros(*batch_size, self.num_points)}

    def _update(self, belief, state, action, delta) -> TensorDict:
        per_env = self.num_points * self.decoder.hidden.out_features
        log_lik = belief["log_lik"] + self._in_blocks(self._log_lik, per_env, state, action, delta)
        log_lik = log_lik - log_lik.amax(-1, keepdim=True)
        # the log posterior is target + the Gaussian prior's log density (up to a constant)
        target = log_lik if self.log_prior_excess is None else log_lik + self.log_prior_excess
        loc, log_var = self._moments(target)
        if self.fit == "reverse_kl":  # from the previous belief and from the moments
            locs, log_vars, values = minimise_free_energy(
                torch.stack((belief["loc"], loc), -2),
                torch.stack((belief["log_var"], log_var), -2),
                lambda z: -self._interpolate(target, z),
                self.prior_loc,
                self.prior_log_var,
                self.nodes,
                self.weights,
                self.fit_iters,
            )
            best = values.argmin(-1, keepdim=True).unsqueeze(-1).expand(-1, 1, self.z_dim)
            loc, log_var = locs.gather(1, best).squeeze(1), log_vars.gather(1, best).squeeze(1)
        return TensorDict(loc=loc, log_var=log_var, log_lik=log_lik, batch_size=belief.batch_size)

    def _log_lik(
        self, state: torch.Tensor, action: torch.Tensor, delta: torch.Tensor
    ) -> torch.Tensor:
        """``log P̂(Δs | s, a, z_g)`` at every grid point, ``[b, G]``.

        :meth:`GaussianDynamicsNet.head` with the ReLU done in place on the one large
        ``[b, G, H]`` tensor (about twice as fast as ``head``).
        """
        dec = self.decoder
        hidden = (dec.hidden_sa(state, action).unsqueeze(-2) + dec.hidden_z(self.grid)).relu_()
        loc, log_var = dec.out(hidden).chunk(2, -1)
        return gaussian_log_prob(delta.unsqueeze(-2), loc, log_var.clamp_min(dec.min_log_var))

    def _log_gaussian_prior(self) -> torch.Tensor:
        """The Gaussian prior's log density on the grid, up to a constant, ``[G]``."""
        return -0.5 * ((self.grid - self.prior_loc).square() * torch.exp(-self.prior_log_var)).sum(
            -1
        )

    def _moments(self, log_lik: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        prob = torch.softmax(log_lik + self._log_gaussian_prior(), -1)
        offset = self.grid - self.prior_loc  # centred for numerical accuracy
        mean = prob @ offset
        var = (prob @ offset.square() - mean.square()).clamp_min(self.grid_step.square() / 12)
        return self.prior_loc + mean, torch.log(var)

    def _interpolate(self, values: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Catmull–Rom (tensor-product cubic) interpolation of grid ``values [b, G]``.

        At points ``z [b, ..., d]``; points outside the grid are clamped to its box.
        """
        n = self.grid_size
        u = ((z - self.grid_low) / self.grid_step).clamp(0, n - 1)
        base = u.floor().clamp(max=n - 2)
        t = u - base
        t2 = t * t
        w = torch.stack((t2 * t, t2, t, torch.ones_like(t)), -1) @ self._basis  # [b, ..., d, 4]
        idx = (base.long().unsqueeze(-1) + self._stencil).clamp(0, n - 1)
        flat, weight = idx[..., 0, :], w[..., 0, :]
        for dim in range(1, z.shape[-1]):  # row-major flat index over the grid's dimensions
            flat = (flat.unsqueeze(-1) * n + idx[..., dim, :].unsqueeze(-2)).flatten(-2)
            weight = (weight.unsqueeze(-1) * w[..., dim, :].unsqueeze(-2)).flatten(-2)
        gathered = values.gather(-1, flat.reshape(len(values), -1)).view_as(weight)
        return (gathered * weight).sum(-1)


class GaussianFilterBelief(BeliefUpdater):
    """Streaming variational filter: the previous belief is the prior of the next transition.

    Each step minimises ``-E_q log P̂(Δs_t | s_t, a_t, z) + KL(q ‖ q_{t-1})`` by ``num_iters``
    natural-gradient steps from ``q_{t-1}`` with a Gauss–Hermite rule of ``num_nodes`` per
    dimension: ``num_nodes**z_dim`` decoder evaluations per env per iteration and no history.
    For ``z_dim = 1`` it equals F's minimiser when the likelihood is Gaussian in ``z``;
    otherwise each projection to a diagonal Gaussian adds an error (posterior correlations
    between latent dims are dropped at every step; see ``benchmarks/belief_accuracy.py``).

    Example:
        >>> updater = GaussianFilterBelief(GaussianDynamicsNet(2, 1, 2))
        >>> belief = updater.init_state(3)
        >>> s = torch.zeros(3, 2)
        >>> updater.update(belief, s, torch.zeros(3, 1), s + 0.1)["log_var"].shape
        torch.Size([3, 2])
    """

    def __init__(
        self,
        decoder: GaussianDynamicsNet | LatentDynamicsDecoder,
        prior_loc: torch.Tensor | Sequence[float] | None = None,
        prior_log_var: torch.Tensor | Sequence[float] | None = None,
        num_iters: int = 1,
        num_nodes: int = 3,
        block_elements: int = 2**19,
    ) -> None:
        if num_iters < 1:
            raise ValueError(f"num_iters={num_iters}; expected an integer >= 1")
        super().__init__(decoder, prior_loc, prior_log_var, block_elements)
        self.num_iters = num_iters
        self._set_quadrature(num_nodes)

    def _update(self, belief, state, action, delta) -> TensorDict:
        h_sa = self.decoder.hidden_sa(state, action).unsqueeze(-2)  # [b, 1, H]
        delta = delta.unsqueeze(-2)

        def neg_log_lik(z: torch.Tensor) -> torch.Tensor:  # [b, N, d] -> [b, N]
            loc, log_var = self.decoder.head(h_sa + self.decoder.hidden_z(z))
            return -gaussian_log_prob(delta, loc, log_var)

        prev_loc, prev_log_var = belief["loc"], belief["log_var"]
        loc, log_var, _ = minimise_free_energy(
            prev_loc,
            prev_log_var,
            neg_log_lik,
            prev_loc,
            prev_log_var,
            self.nodes,
            self.weights,
            self.num_iters,
        )
        return TensorDict(loc=loc, log_var=log_var, batch_size=belief.batch_size)


class _HistoryBelief(BeliefUpdater):
    """Keeps the episode's transitions in the state: ``("history", "state"|"action"|"delta")``
    ``[B, horizon, dim]`` (a ring buffer: past ``horizon`` steps the oldest is overwritten)
    and ``"count" [B]``, the number of transitions seen."""

    def __init__(self, decoder, prior_loc, prior_log_var, horizon: int, block_elements: int):
        if horizon < 1:
            raise ValueError(f"horizon={horizon}; expected an integer >= 1")
        super().__init__(decoder, prior_loc, prior_log_var, block_elements)
        self.horizon = horizon

    def _extra_state(self, batch_size: torch.Size) -> dict[str, torch.Tensor | TensorDict]:
        dec, zeros = self.decoder, self.prior_loc.new_zeros
        history = TensorDict(
            state=zeros(*batch_size, self.horizon, dec.state_dim),
            action=zeros(*batch_size, self.horizon, dec.action_dim),
            delta=zeros(*batch_size, self.horizon, dec.state_dim),
            batch_size=[*batch_size, self.horizon],
        )
        count = torch.zeros(batch_size, dtype=torch.int64, device=self.prior_loc.device)
        return {"history": history, "count": count}

    def _append(self, belief, state, action, delta) -> tuple[TensorDict, torch.Tensor]:
        """The history with this transition written at ``count % horizon``, and the new count."""
        steps = torch.arange(self.horizon, device=state.device)
        write = (steps == (belief["count"] % self.horizon).unsqueeze(-1)).unsqueeze(-1)
        old = belief["history"]
        history = TensorDict(
            state=torch.where(write, state.unsqueeze(-2), old["state"]),
            action=torch.where(write, action.unsqueeze(-2), old["action"]),
            delta=torch.where(write, delta.unsqueeze(-2), old["delta"]),
            batch_size=old.batch_size,
        )
        return history, belief["count"] + 1

    def _history_nll(self, history: TensorDict, count: torch.Tensor) -> ZFunction:
        """``z [b, ..., d] ↦ Σ_k -log P̂(Δs_k | s_k, a_k, z)`` over the stored transitions.

        ``history`` may be cut to its first ``L <= horizon`` slots if ``count <= L``.
        """
        h_sa = self.decoder.hidden_sa(history["state"], history["action"])  # [b, L, H]
        valid = torch.arange(history.shape[-1], device=count.device) < count.unsqueeze(-1)
        delta = history["delta"]

        def neg_log_lik(z: torch.Tensor) -> torch.Tensor:
            extra = z.dim() - 2  # point dims between the env dim and z's last dim
            h_z = self.decoder.hidden_z(z).unsqueeze(-2)  # [b, ..., 1, H]
            h = h_sa.view(h_sa.shape[0], *[1] * extra, *h_sa.shape[1:])
            loc, log_var = self.decoder.head(h + h_z)
            d = delta.view(delta.shape[0], *[1] * extra, *delta.shape[1:])
            nll = -gaussian_log_prob(d, loc, log_var)
            return (nll * valid.view(valid.shape[0], *[1] * extra, -1)).sum(-1)

        return neg_log_lik

    def _new_state(self, loc, log_var, history, count) -> TensorDict:
        return TensorDict(
            loc=loc, log_var=log_var, history=history, count=count, batch_size=count.shape
        )


class VariationalBelief(_HistoryBelief):
    """F over the whole episode, minimised by a few warm-started natural-gradient steps.

    Each transition appends to a history buffer of ``horizon`` steps kept in the state (no
    finite exact sufficient statistic exists for a ReLU decoder's likelihood in ``z``), then
    runs ``num_iters`` variational-online-Newton steps from the previous belief, with
    Gauss–Hermite expectations (``num_nodes`` per dimension). A step costs
    ``num_iters · num_nodes**z_dim · horizon`` decoder evaluations per env: the full buffer is
    evaluated (masked) whatever the step count, to avoid host syncs.

    Example:
        >>> updater = VariationalBelief(GaussianDynamicsNet(2, 1, 1), horizon=10)
        >>> belief = updater.init_state(2)
        >>> s = torch.zeros(2, 2)
        >>> belief = updater.update(belief, s, torch.zeros(2, 1), s + 0.1)
        >>> belief["count"], belief["history", "delta"].shape
        (tensor([1, 1]), torch.Size([2, 10, 2]))
    """

    def __init__(
        self,
        decoder: GaussianDynamicsNet | LatentDynamicsDecoder,
        prior_loc: torch.Tensor | Sequence[float] | None = None,
        prior_log_var: torch.Tensor | Sequence[float] | None = None,
        horizon: int = 200,
        num_iters: int = 2,
        num_nodes: int = 5,
        block_elements: int = 2**19,
    ) -> None:
        if num_iters < 1:
            raise ValueError(f"num_iters={num_iters}; expected an integer >= 1")
        super().__init__(decoder, prior_loc, prior_log_var, horizon, block_elements)
        self.num_iters = num_iters
        self._set_quadrature(num_nodes)

    def _update(self, belief, state, action, delta) -> TensorDict:
        per_env = self.nodes.shape[0] * self.horizon * self.decoder.hidden.out_features
        return self._in_blocks(self._update_block, per_env, belief, state, action, delta)

    def _update_block(self, belief, state, action, delta) -> TensorDict:
        history, count = self._append(belief, state, action, delta)
        neg_log_lik = self._history_nll(history, count)
        loc, log_var, _ = minimise_free_energy(
            belief["loc"],
            belief["log_var"],
            neg_log_lik,
            self.prior_loc,
            self.prior_log_var,
            self.nodes,
            self.weights,
            self.num_iters,
        )
        return self._new_state(loc, log_var, history, count)


class BruteForceBelief(_HistoryBelief):
    """The reference: a fresh multi-start Adam minimisation of F over the history, every step.

    The authors' settings (SPEC §4) are the defaults: Adam with ``lr`` 2e-3, at most
    ``max_iters`` 5000 iterations, each start stopping after ``patience`` 5 iterations without
    a lower F, the best of ``num_starts`` 27 starts (the prior mean, then quasi-random locs
    from the prior, all with the prior's log-variance). The expectation in F uses a
    Gauss–Hermite rule of ``num_nodes`` per dimension, so F is deterministic and ``patience``
    measures progress rather than noise. Slow by design, for tests and benchmarks only: the
    stopping test syncs with the host once per iteration, and empty history slots are cut.

    Example:
        >>> updater = BruteForceBelief(GaussianDynamicsNet(2, 1, 1), horizon=5, max_iters=20,
        ...                            num_starts=2)
        >>> belief = updater.init_state(1)
        >>> s = torch.zeros(1, 2)
        >>> updater.update(belief, s, torch.zeros(1, 1), s + 0.1)["loc"].shape
        torch.Size([1, 1])
    """

    def __init__(
        self,
        decoder: GaussianDynamicsNet | LatentDynamicsDecoder,
        prior_loc: torch.Tensor | Sequence[float] | None = None,
        prior_log_var: torch.Tensor | Sequence[float] | None = None,
        horizon: int = 200,
        lr: float = 2e-3,
        max_iters: int = 5000,
        patience: int = 5,
        num_starts: int = 27,
        num_nodes: int = 5,
        block_elements: int = 2**21,
    ) -> None:
        for name, value in (
            ("max_iters", max_iters),
            ("patience", patience),
            ("num_starts", num_starts),
        ):
            if value < 1:
                raise ValueError(f"{name}={value}; expected an integer >= 1")
        super().__init__(decoder, prior_loc, prior_log_var, horizon, block_elements)
        self.lr, self.max_iters, self.patience = lr, max_iters, patience
        self._set_quadrature(num_nodes, min_nodes=1)
        starts = torch.zeros(num_starts, self.z_dim)
        if num_starts > 1:  # the prior mean, then scrambled-Sobol normal points
            sobol = torch.quasirandom.SobolEngine(self.z_dim, scramble=True, seed=0)
            u = sobol.draw(num_starts - 1).clamp(1e-3, 1 - 1e-3)
            starts[1:] = math.sqrt(2.0) * torch.erfinv(2 * u - 1)
        self.register_buffer("starts", starts, persistent=False)

    def _objective(
        self, neg_log_lik: ZFunction, loc: torch.Tensor, log_var: torch.Tensor
    ) -> torch.Tensor:
        z = loc.unsqueeze(-2) + torch.exp(0.5 * log_var).unsqueeze(-2) * self.nodes  # [b, S, N, d]
        expected = (neg_log_lik(z) * self.weights).sum(-1)
        return expected + gaussian_kl(loc, log_var, self.prior_loc, self.prior_log_var)

    def _update(self, belief, state, action, delta) -> TensorDict:
        points = self.starts.shape[0] * self.nodes.shape[0]
        per_env = points * self.horizon * self.decoder.hidden.out_features
        return self._in_blocks(self._update_block, per_env, belief, state, action, delta)

    def _update_block(self, belief, state, action, delta) -> TensorDict:
        history, count = self._append(belief, state, action, delta)
        length = min(int(count.max()), self.horizon)  # skip empty slots (a host sync)
        neg_log_lik = self._history_nll(history[:, :length], count)
        shape = (count.shape[0], *self.starts.shape)
        prior_std = torch.exp(0.5 * self.prior_log_var)
        params = [
            (self.prior_loc + prior_std * self.starts).expand(shape).clone(),
            self.prior_log_var.expand(shape).clone(),
        ]
        moments = [[torch.zeros_like(p), torch.zeros_like(p)] for p in params]
        best_value = params[0].new_full(shape[:2], math.inf)
        best = [p.clone() for p in params]
        since_best = torch.zeros_like(best_value, dtype=torch.int64)
        beta1, beta2, eps = 0.9, 0.999, 1e-8
        for it in range(1, self.max_iters + 1):
            with torch.enable_grad():
                leaves = [p.requires_grad_() for p in params]
                value = self._objective(neg_log_lik, *leaves)
                grads = torch.autograd.grad(value.sum(), leaves)
            value = value.detach()
            improved = value < best_value
            best_value = torch.where(improved, value, best_value)
            best = [
                torch.where(improved.unsqueeze(-1), p.detach(), b)
                for p, b in zip(params, best, strict=True)
            ]
            since_best = torch.where(improved, 0, since_best + 1)
            active = (since_best < self.patience).unsqueeze(-1)
            if not bool(active.any()):
                break
            for i, (p, g) in enumerate(zip(params, grads, strict=True)):
                m, v = moments[i]
                m = torch.where(active, torch.lerp(m, g, 1 - beta1), m)
                v = torch.where(active, torch.lerp(v, g.square(), 1 - beta2), v)
                moments[i] = [m, v]
                step = self.lr * (m / (1 - beta1**it)) / ((v / (1 - beta2**it)).sqrt() + eps)
                params[i] = torch.where(active, p.detach() - step, p.detach())
        choice = best_value.argmin(-1)
        rows = torch.arange(shape[0], device=choice.device)
        return self._new_state(best[0][rows, choice], best[1][rows, choice], history, count)


class BeliefUpdate(TensorDictModuleBase):
    """A :class:`BeliefUpdater` as a TensorDictModule: one belief step per transition.

    Reads ``state_key``, ``action_key``, ``next_state_key`` and the belief sub-tensordict at
    ``belief_key``; writes the updated belief at ``out_key`` (default ``("next", belief_key)``).

    Example:
        >>> from tensordict import TensorDict
        >>> updater = GridBelief(GaussianDynamicsNet(2, 1, 1), grid_size=16)
        >>> module = BeliefUpdate(updater)
        >>> td = TensorDict(observation=torch.zeros(3, 2), action=torch.zeros(3, 1),
        ...                 next=TensorDict(observation=torch.ones(3, 2), batch_size=[3]),
        ...                 belief=updater.init_state(3), batch_size=[3])
        >>> module(td)["next", "belief", "loc"].shape
        torch.Size([3, 1])
    """

    def __init__(
        self,
        updater: BeliefUpdater,
        state_key: NestedKey = "observation",
        action_key: NestedKey = "action",
        next_state_key: NestedKey = ("next", "observation"),
        belief_key: NestedKey = "belief",
        out_key: NestedKey | None = None,
    ) -> None:
        super().__init__()
        self.updater = updater
        self.state_key, self.action_key, self.next_state_key = state_key, action_key, next_state_key
        self.belief_key = belief_key
        if out_key is None:
            out_key = ("next", *((belief_key,) if isinstance(belief_key, str) else belief_key))
        self.out_key = out_key
        leaves = list(updater.init_state(1).keys(include_nested=True, leaves_only=True))
        self.in_keys = [state_key, action_key, next_state_key] + [
            _join(belief_key, leaf) for leaf in leaves
        ]
        self.out_keys = [_join(out_key, leaf) for leaf in leaves]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        belief = self.updater.update(
            tensordict.get(self.belief_key),
            tensordict.get(self.state_key),
            tensordict.get(self.action_key),
            tensordict.get(self.next_state_key),
        )
        tensordict.set(self.out_key, belief)
        return tensordict


def _join(prefix: NestedKey, key: NestedKey) -> tuple[str, ...]:
    as_tuple = lambda k: (k,) if isinstance(k, str) else tuple(k)  # noqa: E731
    return (*as_tuple(prefix), *as_tuple(key))
