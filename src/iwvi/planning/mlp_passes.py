"""The MLP passes of the fused SAC update: forward with saved activations, weight and input
gradients, for one network (``[out, in]`` weights) or twin networks stacked as ``[2, out, in]``,
optionally with bfloat16 hidden layers."""

from __future__ import annotations

from typing import NamedTuple

import torch

__all__ = ["NARROW", "Activations", "StackedMLP", "Weights", "affine", "mm", "relu_grad"]


def affine(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``x wᵀ + b`` for one layer (``w`` ``[out, in]``) or stacked layers (``[2, out, in]``)."""
    if w.dim() == 2:
        return torch.addmm(b, x, w.t())
    return torch.baddbmm(b.unsqueeze(-2), x, w.mT)


NARROW = 16
"""Products ``a @ b`` whose ``b`` has fewer columns than this (and ``a`` at least this many)
are computed as ``(bᵀ aᵀ)ᵀ`` (0 turns the transposed orientation off)."""


def mm(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``a @ b`` as ``mm`` or ``bmm`` (``matmul``'s generic path is slower in bfloat16).

    A product with a long inner dimension and few output columns (the first layer's weight
    gradient ``dpᵀ x`` and the input gradient ``dp W₀``, with 4 to 17 input features) is
    computed in the transposed orientation, ``(bᵀ aᵀ)ᵀ``, and made contiguous: the BLAS
    kernels of this shape run 4-5× faster that way on the CPUs measured
    (docs/performance.md, "Narrow products").

    Example:
        >>> a, b = torch.randn(256, 256), torch.randn(256, 5)
        >>> torch.allclose(mm(a, b), a @ b, atol=1e-4)
        True
    """
    if b.shape[-1] < NARROW <= a.shape[-1]:
        return _mm(b.mT, a.mT).mT.contiguous()
    return _mm(a, b)


def _mm(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.mm(a, b) if a.dim() == 2 else torch.bmm(a, b)


def relu_grad(grad: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """The gradient through a ReLU whose output was ``out``."""
    return torch.ops.aten.threshold_backward(grad, out, 0)


class Activations(NamedTuple):
    """What the backward passes need of a forward pass."""

    inputs: torch.Tensor
    """The MLP's input (float32)."""
    hidden: list[torch.Tensor]
    """Hidden activations (compute dtype): ReLU outputs, except the last hidden layer's
    pre-activation (its ReLU output is :attr:`last`); both give the same ReLU mask."""
    last: torch.Tensor
    """The last hidden activation in float32 (input of the float32 head)."""


class Weights(NamedTuple):
    """The weights of one update, prepared once and shared by the forwards and backwards."""

    first: torch.Tensor
    """First-layer weight with its bias as an extra input column (float32)."""
    hidden_biases: list[torch.Tensor]
    """Biases of the hidden×hidden layers (compute dtype)."""
    compute: list[torch.Tensor]
    """Every layer's weight in the compute dtype."""


class StackedMLP:
    """Forward and manual backward of a ReLU MLP given as ``[(weight, bias), ...]``.

    Hidden activations and the matmuls that produce or consume them use ``dtype``; the
    first layer (on ``[x, 1]``, so its bias needs no broadcast copy) and the head stay in
    float32. Weights may be stacked ``[2, out, in]`` (twin Q-networks): activations are then
    ``[2, rows, features]``.
    """

    def __init__(self, layers: list[tuple[torch.Tensor, ...]], dtype: torch.dtype) -> None:
        self.layers, self.dtype = layers, dtype

    def prepare(self) -> Weights:
        (w0, b0), *hidden, _ = self.layers
        return Weights(
            first=torch.cat([w0, b0.unsqueeze(-1)], -1),
            hidden_biases=[b.to(self.dtype) for _, b in hidden],
            compute=[w.to(self.dtype) for w, _ in self.layers],
        )

    def forward(self, x: torch.Tensor, weights: Weights) -> tuple[Activations, torch.Tensor]:
        w_out, b_out = self.layers[-1]
        x1 = torch.cat([x, x.new_ones(*x.shape[:-1], 1)], -1)
        h = mm(x1, weights.first.mT).relu_()
        acts, last = [h.to(self.dtype)], h
        for i, (w, b) in enumerate(zip(weights.compute[1:-1], weights.hidden_biases, strict=True)):
            pre = affine(acts[-1], w, b)
            if i < len(weights.hidden_biases) - 1:
                acts.append(pre.relu_())
            else:
                # ReLU and float32 cast in one pass; the pre-activation gives the same mask.
                acts.append(pre)
                last = torch.maximum(pre, pre.new_zeros(1, dtype=torch.float32))
        return Activations(x, acts, last), affine(last, w_out, b_out)

    def param_grads(
        self, acts: Activations, d_out: torch.Tensor, weights: Weights
    ) -> list[torch.Tensor]:
        """``[dW0, db0, dW1, db1, ...]`` from the output gradient ``d_out``."""
        grads = [mm(d_out.mT, acts.last), d_out.sum(-2)]
        d_h = mm(d_out.to(self.dtype), weights.compute[-1])
        for i in reversed(range(len(acts.hidden))):
            dp = relu_grad(d_h, acts.hidden[i])
            inputs = acts.hidden[i - 1] if i else acts.inputs.to(self.dtype)
            grads[:0] = [mm(dp.mT, inputs).float(), dp.sum(-2).float()]
            if i:
                d_h = mm(dp, weights.compute[i])
        return grads

    def input_grad(self, acts: Activations, d_out: torch.Tensor, weights: Weights) -> torch.Tensor:
        """Gradient with respect to the input from the output gradient ``d_out``."""
        d_h = mm(d_out.to(self.dtype), weights.compute[-1])
        for i in reversed(range(len(acts.hidden))):
            d_h = mm(relu_grad(d_h, acts.hidden[i]), weights.compute[i])
        return d_h.float()
