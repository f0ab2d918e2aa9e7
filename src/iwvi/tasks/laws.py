"""Laws of the task parameters: what a family draws once per episode.

A law samples ``[*batch, dim]`` parameter vectors in batched torch, knows its support
(:meth:`ParamLaw.contains`, for validation) and the smallest box around it
(:attr:`ParamLaw.low`, :attr:`ParamLaw.high`, for figures and ranges), and prints itself
(``repr``) so that a family shows the law it really uses.

Example:
    >>> law = IndependentLaws(
    ...     LogUniform([0.01], [1.0], names=["friction"]),
    ...     RandomSign(UniformBox([0.2], [0.5], names=["wind"])),
    ... )
    >>> law
    IndependentLaws(LogUniform(friction=[0.01, 1]), RandomSign(UniformBox(wind=[0.2, 0.5])))
    >>> x = law.sample((1000,), torch.Generator().manual_seed(0))
    >>> x.shape, bool(law.contains(x).all()), law.low.tolist(), law.high.tolist()
    (torch.Size([1000, 2]), True, [0.009999999776482582, -0.5], [1.0, 0.5])
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence

import torch

__all__ = [
    "DiscreteChoice",
    "IndependentLaws",
    "LogUniform",
    "ParamLaw",
    "RandomSign",
    "UniformBox",
]


def _device(generator: torch.Generator | None, device) -> torch.device:
    if generator is not None:
        return generator.device
    return torch.device(device) if device is not None else torch.device("cpu")


def _names(names: Sequence[str] | None, dim: int, law: str) -> list[str]:
    names = list(names) if names is not None else [f"dim{i}" for i in range(dim)]
    if len(names) != dim:
        raise ValueError(f"{law}: {len(names)} names for {dim} dimension(s)")
    return names


class ParamLaw(abc.ABC):
    """A distribution of task-parameter vectors.

    Subclasses call ``super().__init__(low, high, names)`` with the smallest box that holds
    the support, and implement :meth:`sample`, :meth:`contains` and ``__repr__``.

    Attributes:
        low, high: ``[dim]`` float tensors, the bounding box of the support.
        names: one name per dimension (error messages, figures, ``repr``).
    """

    def __init__(
        self, low: Sequence[float], high: Sequence[float], names: Sequence[str] | None
    ) -> None:
        law = type(self).__name__
        self.low = torch.as_tensor(low, dtype=torch.float32).reshape(-1)
        self.high = torch.as_tensor(high, dtype=torch.float32).reshape(-1)
        if self.low.shape != self.high.shape:
            raise ValueError(
                f"{law}: low {tuple(self.low.shape)} and high {tuple(self.high.shape)} "
                "must have the same length"
            )
        self.names = _names(names, self.low.numel(), law)
        for name, lo, hi in zip(self.names, self.low.tolist(), self.high.tolist(), strict=True):
            if not hi >= lo:
                raise ValueError(f"{law}: range of {name!r} is [{lo}, {hi}]; expected low <= high")

    @property
    def dim(self) -> int:
        """Number of parameters."""
        return self.low.numel()

    @abc.abstractmethod
    def sample(
        self,
        batch_shape: Sequence[int],
        generator: torch.Generator | None = None,
        device: torch.device | str | None = None,
    ) -> torch.Tensor:
        """Draws ``[*batch_shape, dim]`` parameter vectors (on the generator's device)."""

    @abc.abstractmethod
    def contains(self, x: torch.Tensor) -> torch.Tensor:
        """``[*batch]`` bool: whether each vector of ``x [*batch, dim]`` is in the support."""

    def _ranges(self) -> str:
        return ", ".join(
            f"{n}=[{lo:g}, {hi:g}]"
            for n, lo, hi in zip(self.names, self.low.tolist(), self.high.tolist(), strict=True)
        )


class UniformBox(ParamLaw):
    """A box ``[low, high]`` per dimension, sampled uniformly.

    Args:
        low: lower bounds, one per dimension.
        high: upper bounds, one per dimension (``high >= low``).
        names: optional names of the dimensions, used in error messages.

    Example:
        >>> box = UniformBox([0.0, -1.0], [0.3, 1.0])
        >>> box.sample((5,)).shape
        torch.Size([5, 2])
    """

    def __init__(
        self, low: Sequence[float], high: Sequence[float], names: Sequence[str] | None = None
    ) -> None:
        super().__init__(low, high, names)

    def sample(self, batch_shape, generator=None, device=None) -> torch.Tensor:
        u = torch.rand(
            (*batch_shape, self.dim), generator=generator, device=_device(generator, device)
        )
        low, high = self.low.to(u.device), self.high.to(u.device)
        return low + (high - low) * u

    def contains(self, x: torch.Tensor) -> torch.Tensor:
        low, high = self.low.to(x.device), self.high.to(x.device)
        return ((x >= low) & (x <= high)).all(-1)

    def __repr__(self) -> str:
        return f"UniformBox({self._ranges()})"


class LogUniform(ParamLaw):
    """``log x`` uniform on ``[log low, log high]`` per dimension (``0 < low <= high``).

    For a scale that spans orders of magnitude (a friction from 0.01 to 1): each decade is
    as likely as the others.

    Example:
        >>> law = LogUniform([0.01], [1.0], names=["friction"])
        >>> x = law.sample((10_000,), torch.Generator().manual_seed(0))
        >>> round(float((x < 0.1).float().mean()), 1)  # half the mass below the middle decade
        0.5
    """

    def __init__(
        self, low: Sequence[float], high: Sequence[float], names: Sequence[str] | None = None
    ) -> None:
        super().__init__(low, high, names)
        for name, lo in zip(self.names, self.low.tolist(), strict=True):
            if not lo > 0:
                raise ValueError(f"LogUniform: low of {name!r} is {lo}; expected > 0")

    def sample(self, batch_shape, generator=None, device=None) -> torch.Tensor:
        u = torch.rand(
            (*batch_shape, self.dim), generator=generator, device=_device(generator, device)
        )
        log_low, log_high = self.low.to(u.device).log(), self.high.to(u.device).log()
        return torch.exp(log_low + (log_high - log_low) * u).clamp(
            self.low.to(u.device), self.high.to(u.device)
        )

    def contains(self, x: torch.Tensor) -> torch.Tensor:
        low, high = self.low.to(x.device), self.high.to(x.device)
        return ((x >= low) & (x <= high)).all(-1)

    def __repr__(self) -> str:
        return f"LogUniform({self._ranges()})"


class DiscreteChoice(ParamLaw):
    """One of ``K`` parameter vectors, drawn with probabilities ``probs`` (uniform by default).

    Args:
        values: ``K`` vectors of ``dim`` values (or ``K`` numbers for one parameter).
        probs: ``K`` non-negative weights (normalised here); ``None``: uniform.
        names: optional names of the dimensions.

    Example:
        >>> law = DiscreteChoice([0.5, 1.0, 2.0], names=["mass"])
        >>> law
        DiscreteChoice(mass in {0.5, 1, 2})
        >>> law.sample((4,), torch.Generator().manual_seed(0)).squeeze(-1).tolist()
        [2.0, 2.0, 1.0, 2.0]
    """

    def __init__(
        self,
        values: Sequence[float] | Sequence[Sequence[float]],
        probs: Sequence[float] | None = None,
        names: Sequence[str] | None = None,
    ) -> None:
        table = torch.as_tensor(values, dtype=torch.float32)
        table = table.reshape(-1, 1) if table.dim() == 1 else table
        if table.dim() != 2 or table.shape[0] == 0:
            raise ValueError(
                f"DiscreteChoice: values of shape {tuple(table.shape)}; expected K numbers or "
                "K vectors of equal length (K >= 1)"
            )
        weights = torch.ones(table.shape[0]) if probs is None else torch.as_tensor(probs).float()
        if weights.shape != (table.shape[0],) or (weights < 0).any() or not weights.sum() > 0:
            raise ValueError(
                f"DiscreteChoice: probs={list(map(float, weights.reshape(-1)))}; expected "
                f"{table.shape[0]} non-negative weights with a positive sum"
            )
        super().__init__(table.min(0).values, table.max(0).values, names)
        self.values, self.probs = table, weights / weights.sum()

    def sample(self, batch_shape, generator=None, device=None) -> torch.Tensor:
        dev = _device(generator, device)
        count = math.prod(batch_shape)
        index = torch.multinomial(self.probs.to(dev), count, replacement=True, generator=generator)
        return self.values.to(dev)[index].reshape(*batch_shape, self.dim)

    def contains(self, x: torch.Tensor) -> torch.Tensor:
        values = self.values.to(x.device, x.dtype)
        close = torch.isclose(x.unsqueeze(-2), values, rtol=1e-6, atol=1e-7).all(-1)
        return close.any(-1)

    def __repr__(self) -> str:
        if self.dim == 1:
            choices = ", ".join(f"{v:g}" for v in self.values[:, 0].tolist())
            return f"DiscreteChoice({self.names[0]} in {{{choices}}})"
        rows = ", ".join(
            "(" + ", ".join(f"{v:g}" for v in row) + ")" for row in self.values.tolist()
        )
        return f"DiscreteChoice(({', '.join(self.names)}) in {{{rows}}})"


class RandomSign(ParamLaw):
    """A magnitude drawn from ``magnitude``, its sign then flipped with probability 1/2.

    Each dimension of ``dims`` (all by default) gets its own independent sign, so the
    support is ``magnitude``'s mirrored onto the negative side: ``±[0.2, 0.5]`` is two
    disjoint intervals. The magnitude law's support on those dimensions must be ``>= 0``.

    Args:
        magnitude: the law of the absolute values.
        dims: indices of the dimensions that get a random sign; ``None``: all.

    Example:
        >>> law = RandomSign(UniformBox([0.2], [0.5], names=["wind"]))
        >>> x = law.sample((1000,), torch.Generator().manual_seed(0))
        >>> bool(((x.abs() >= 0.2) & (x.abs() <= 0.5)).all()), bool((x < 0).any() and (x > 0).any())
        (True, True)
        >>> law.contains(torch.tensor([[0.0], [-0.3]])).tolist()
        [False, True]
    """

    def __init__(self, magnitude: ParamLaw, dims: Sequence[int] | None = None) -> None:
        if not isinstance(magnitude, ParamLaw):
            raise TypeError(f"RandomSign: magnitude must be a ParamLaw, got {magnitude!r}")
        dims = list(range(magnitude.dim)) if dims is None else [int(d) for d in dims]
        if any(not 0 <= d < magnitude.dim for d in dims):
            raise ValueError(f"RandomSign: dims={dims}; expected indices in [0, {magnitude.dim})")
        for d in dims:
            if magnitude.low[d] < 0:
                raise ValueError(
                    f"RandomSign: magnitude of {magnitude.names[d]!r} reaches "
                    f"{float(magnitude.low[d])}; expected a law on values >= 0"
                )
        self.magnitude = magnitude
        self.signed = torch.zeros(magnitude.dim, dtype=torch.bool)
        self.signed[dims] = True
        low = torch.where(self.signed, -magnitude.high, magnitude.low)
        super().__init__(low, magnitude.high, magnitude.names)

    def sample(self, batch_shape, generator=None, device=None) -> torch.Tensor:
        x = self.magnitude.sample(batch_shape, generator, device)
        flip = torch.rand(x.shape, generator=generator, device=x.device) < 0.5
        return torch.where(flip & self.signed.to(x.device), -x, x)

    def contains(self, x: torch.Tensor) -> torch.Tensor:
        return self.magnitude.contains(torch.where(self.signed.to(x.device), x.abs(), x))

    def __repr__(self) -> str:
        if bool(self.signed.all()):
            return f"RandomSign({self.magnitude!r})"
        dims = self.signed.nonzero().flatten().tolist()
        return f"RandomSign({self.magnitude!r}, dims={dims})"


class IndependentLaws(ParamLaw):
    """Independent laws side by side: their dimensions concatenated, in order.

    Example:
        >>> law = IndependentLaws(UniformBox([0.0], [1.0], ["a"]), DiscreteChoice([1, 2], names=["b"]))
        >>> law.dim, law.names
        (2, ['a', 'b'])
    """

    def __init__(self, *laws: ParamLaw) -> None:
        if not laws or not all(isinstance(law, ParamLaw) for law in laws):
            raise TypeError(f"IndependentLaws: expected one or more ParamLaws, got {laws!r}")
        self.laws = laws
        super().__init__(
            torch.cat([law.low for law in laws]),
            torch.cat([law.high for law in laws]),
            [name for law in laws for name in law.names],
        )

    def sample(self, batch_shape, generator=None, device=None) -> torch.Tensor:
        return torch.cat([law.sample(batch_shape, generator, device) for law in self.laws], -1)

    def contains(self, x: torch.Tensor) -> torch.Tensor:
        parts = x.split([law.dim for law in self.laws], dim=-1)
        inside = [law.contains(part) for law, part in zip(self.laws, parts, strict=True)]
        return torch.stack(inside, -1).all(-1)

    def __repr__(self) -> str:
        return f"IndependentLaws({', '.join(repr(law) for law in self.laws)})"
