"""Where the planner's simulated rollouts start and how long they run (docs/concepts.md,
"A model that knows where it is wrong")."""

from __future__ import annotations

from dataclasses import dataclass

from iwvi.utils.checks import check_field

__all__ = ["SIM_STARTS", "SimConfig"]

SIM_STARTS = ("initial_law", "offline")
"""``sim.start``: the family's initial law with the prior belief (the paper's full-horizon
episodes), or an offline state with the belief of its episode's prefix (branched rollouts)."""


@dataclass
class SimConfig:
    """The planner's rollouts in the simulation BAMDP. The MM test's J and the occupancy
    data of ŵ always run full-horizon episodes from the initial law (eqs. 5 and 8).

    Example:
        >>> SimConfig(start="offline", rollout_length=5).branched
        True
        >>> SimConfig(start="data")
        Traceback (most recent call last):
        ...
        ValueError: SimConfig: start='data'; expected one of ('initial_law', 'offline')
    """

    start: str = "initial_law"
    """``initial_law``: episodes from the family's initial law and the prior belief;
    ``offline``: rollouts branched from offline states, each with its prefix belief"""
    rollout_length: int | None = None
    """steps before a planning rollout is truncated (the critic bootstraps there);
    ``None``: the family's horizon"""

    def __post_init__(self) -> None:
        check_field(self, "start", self.start in SIM_STARTS, f"one of {SIM_STARTS}")
        length = self.rollout_length
        check_field(self, "rollout_length", length is None or length >= 1, ">= 1 or None")

    @property
    def branched(self) -> bool:
        """Whether planning rollouts start from the offline data."""
        return self.start == "offline"
