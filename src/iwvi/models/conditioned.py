"""Task-conditioned regressors: the penalty model û and the density-ratio model ŵ (eqs. 13 and 14)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from iwvi.models.nets import Affine, mlp

__all__ = ["ConditionedMLP", "DensityRatioModel", "PenaltyModel"]


class ConditionedMLP(nn.Module):
    """``cat(inputs) → hidden (tanh) → 1``, with fixed input standardisation and an output map.

    Args:
        in_dim: total input size.
        hidden: hidden widths.
        output: ``"identity"`` or ``"softplus_clamped"`` (softplus, clamped to ``clamp``).
        clamp: output range of ``softplus_clamped``.
        standardize_inputs: ``input_norm`` is an :class:`~iwvi.models.Affine` (identity until
            :meth:`fit_input_norm` sets it to the data's mean and std); ``False``: the network
            reads raw inputs (``input_norm`` is ``nn.Identity``, as the authors' code).

    Example:
        >>> net = ConditionedMLP(5, (16, 16), "softplus_clamped")
        >>> bool((net(torch.zeros(3, 2), torch.zeros(3, 3)) > 0).all())
        True
        >>> raw = ConditionedMLP(5, (16,), standardize_inputs=False)
        >>> raw.fit_input_norm(torch.randn(10, 5))  # a no-op: raw inputs
        >>> type(raw.input_norm).__name__
        'Identity'
    """

    def __init__(
        self,
        in_dim: int,
        hidden: Sequence[int],
        output: str = "identity",
        clamp: tuple[float, float] = (1e-8, 1e8),
        standardize_inputs: bool = True,
    ) -> None:
        super().__init__()
        if output not in ("identity", "softplus_clamped"):
            raise ValueError(f"output={output!r}; expected 'identity' or 'softplus_clamped'")
        self.standardize_inputs = bool(standardize_inputs)
        self.input_norm = Affine(in_dim) if standardize_inputs else nn.Identity()
        self.body = mlp(in_dim, hidden, 1, activation=nn.Tanh)
        self.output, self.clamp = output, clamp

    @property
    def input_norm_fitted(self) -> bool:
        """Whether the input statistics are set (always, for a raw-input network)."""
        return not self.standardize_inputs or bool(self.input_norm.fitted)

    @torch.no_grad()
    def fit_input_norm(self, x: torch.Tensor) -> None:
        """Standardises the inputs by ``x``'s mean and std (``[..., in_dim]``, the concatenated
        inputs); does nothing for a raw-input network."""
        if self.standardize_inputs:
            self.input_norm.fit(x)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        out = self.body(self.input_norm(torch.cat(inputs, -1)))
        if self.output == "softplus_clamped":
            out = nn.functional.softplus(out).clamp(*self.clamp)
        return out


_TASK_KEYS = ("observation", "action", "z", "task_loc", "task_log_var")


class PenaltyModel(TensorDictModule):
    """û_{m,θ,z}(s, a): regression of the decoder's −log-likelihood (eq. 13; docs/concepts.md,
    "The penalty").

    Reads ``(s, a, z, μ_m, log σ²_m)`` and writes ``out_key`` ``[..., 1]``.
    ``standardize_inputs=False`` feeds them raw (see :class:`ConditionedMLP`).

    Example:
        >>> from tensordict import TensorDict
        >>> u = PenaltyModel(state_dim=2, action_dim=1, z_dim=1)
        >>> td = TensorDict({k: torch.zeros(4, d) for k, d in
        ...     zip(("observation", "action", "z", "task_loc", "task_log_var"), (2, 1, 1, 1, 1))},
        ...     batch_size=[4])
        >>> u(td)["penalty"].shape
        torch.Size([4, 1])
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        z_dim: int,
        hidden: Sequence[int] = (16, 16, 16),
        in_keys: Sequence = _TASK_KEYS,
        out_key="penalty",
        standardize_inputs: bool = True,
    ) -> None:
        in_dim = state_dim + action_dim + 3 * z_dim
        net = ConditionedMLP(in_dim, hidden, standardize_inputs=standardize_inputs)
        super().__init__(net, in_keys=list(in_keys), out_keys=[out_key])

    @property
    def net(self) -> ConditionedMLP:
        return self.module


class DensityRatioModel(TensorDictModule):
    """ŵ(s, a, z, μ_m) ≈ d̂^π_{θ,z}(s, a) / d^off_m(s, a) (Algorithm 3, eq. 14): softplus, clamped.

    ``standardize_inputs=False`` feeds the inputs raw (see :class:`ConditionedMLP`).

    Example:
        >>> from tensordict import TensorDict
        >>> w = DensityRatioModel(state_dim=2, action_dim=1, z_dim=1)
        >>> td = TensorDict(observation=torch.zeros(4, 2), action=torch.zeros(4, 1),
        ...                 z=torch.zeros(4, 1), task_loc=torch.zeros(4, 1), batch_size=[4])
        >>> w(td)["ratio"].shape
        torch.Size([4, 1])
    """

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        z_dim: int,
        hidden: Sequence[int] = (32, 32, 32),
        clamp: tuple[float, float] = (1e-8, 1e8),
        in_keys: Sequence = _TASK_KEYS[:4],
        out_key="ratio",
        standardize_inputs: bool = True,
    ) -> None:
        in_dim = state_dim + action_dim + 2 * z_dim
        net = ConditionedMLP(in_dim, hidden, "softplus_clamped", clamp, standardize_inputs)
        super().__init__(net, in_keys=list(in_keys), out_keys=[out_key])

    @property
    def net(self) -> ConditionedMLP:
        return self.module
