"""The reference belief for accuracy checks: the authors' brute-force update (docs/concepts.md, "Belief updates").

Not part of the library: it is what the fast updaters of :mod:`iwvi.models.belief` are
measured against, by ``studies/belief_accuracy.py``, ``benchmarks/bench_belief.py``,
``benchmarks/bench_sim_env.py`` and ``tests/test_belief.py`` (as ``benchmarks.belief_reference``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDict

from iwvi.models.belief import HistoryBelief, ZFunction, gaussian_kl
from iwvi.models.decoder import GaussianDynamicsNet, LatentDynamicsDecoder

__all__ = ["BruteForceBelief"]


class BruteForceBelief(HistoryBelief):
    """The reference: a fresh multi-start Adam minimisation of F over the history, every step.

    The authors' settings (docs/concepts.md, "Belief updates") are the defaults: Adam with ``lr`` 2e-3, at most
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
