"""The grid belief: the exact log-posterior on a fixed grid over ``z``, fitted by a Gaussian."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDict

from iwvi.models.belief.base import BeliefUpdater
from iwvi.models.belief.numerics import ZFunction, minimise_free_energy
from iwvi.models.decoder import GaussianDynamicsNet, LatentDynamicsDecoder, gaussian_log_prob

__all__ = ["MAX_GRID_Z_DIM", "GridBelief"]

MAX_GRID_Z_DIM = 3
"""The largest ``z_dim`` of a grid (``grid_size**z_dim`` points)."""
# Catmull–Rom cubic: weights of the points (i-1, i, i+1, i+2) are (t³, t², t, 1) @ this.
_CATMULL_ROM = (
    (-0.5, 1.5, -1.5, 0.5),
    (1.0, -2.5, 2.0, -0.5),
    (-0.5, 0.0, 0.5, 0.0),
    (0.0, 1.0, 0.0, 0.0),
)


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
        super().__init__(decoder, prior_loc, prior_log_var, block_elements)
        z_dim = self.z_dim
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

    @classmethod
    def from_config(
        cls,
        config: Any,
        decoder: GaussianDynamicsNet | LatentDynamicsDecoder,
        prior_loc: torch.Tensor,
        prior_log_var: torch.Tensor,
        horizon: int,
        prior_density: ZFunction | None = None,
    ) -> GridBelief:
        """``config.grid_size`` and ``config.grid_span``, with ``prior_density`` exact.

        Example:
            >>> from iwvi.config import BeliefConfig
            >>> net = GaussianDynamicsNet(2, 1, 1)
            >>> config = BeliefConfig(grid_size=8)
            >>> GridBelief.from_config(config, net, torch.zeros(1), torch.zeros(1), 200).num_points
            8
        """
        return cls(
            decoder,
            prior_loc,
            prior_log_var,
            grid_size=config.grid_size,
            span=config.grid_span,
            prior_density=prior_density,
        )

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
