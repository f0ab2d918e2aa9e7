"""The base of the updaters that keep the episode's transitions in the belief state."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict

from iwvi.models.belief.base import BeliefUpdater
from iwvi.models.belief.numerics import ZFunction
from iwvi.models.decoder import GaussianDynamicsNet, LatentDynamicsDecoder, gaussian_log_prob

__all__ = ["HistoryBelief"]


class HistoryBelief(BeliefUpdater):
    """Base of the updaters that keep the episode's transitions in the belief state.

    The state holds ``("history", "state"|"action"|"delta") [B, horizon, dim]`` (a ring
    buffer: past ``horizon`` steps the oldest is overwritten) and ``"count" [B]``, the number
    of transitions seen. A subclass's :meth:`_update` appends with :meth:`_append`, evaluates
    F's likelihood term with :meth:`_history_nll` and returns :meth:`_new_state`.

    Args:
        decoder: see :class:`~iwvi.models.belief.base.BeliefUpdater`.
        prior_loc: see :class:`~iwvi.models.belief.base.BeliefUpdater`.
        prior_log_var: see :class:`~iwvi.models.belief.base.BeliefUpdater`.
        horizon: transitions kept.
        block_elements: see :class:`~iwvi.models.belief.base.BeliefUpdater`.

    Example:
        >>> from iwvi.models import GaussianDynamicsNet
        >>> from iwvi.models.belief import VariationalBelief
        >>> updater = VariationalBelief(GaussianDynamicsNet(2, 1, 1), horizon=10)
        >>> isinstance(updater, HistoryBelief), updater.init_state(3)["history"].shape
        (True, torch.Size([3, 10]))
    """

    def __init__(
        self,
        decoder: GaussianDynamicsNet | LatentDynamicsDecoder,
        prior_loc: torch.Tensor | Sequence[float] | None,
        prior_log_var: torch.Tensor | Sequence[float] | None,
        horizon: int,
        block_elements: int,
    ) -> None:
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
