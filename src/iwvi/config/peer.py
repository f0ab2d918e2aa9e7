"""The config of an offline-RL peer: the algorithm, what its policy sees, and its budget.

A peer is a model-free offline-RL method trained on a run's own offline dataset and
evaluated on that run's evaluation tasks (``recipes/baselines.py``; docs/concepts.md,
"Peers"). The settings of each algorithm follow TorchRL's offline sota-implementations.

Example:
    >>> PeerRunConfig(algo="iql", context="belief").peer.iql.expectile
    0.7
    >>> PeerRunConfig(algo="awac")
    Traceback (most recent call last):
    ...
    ValueError: PeerRunConfig: algo='awac'; expected one of ('td3bc', 'iql', 'cql', 'bc')
"""

from __future__ import annotations

from dataclasses import dataclass, field

from iwvi.config.run import RunConfig
from iwvi.utils.checks import check_field

__all__ = [
    "PEER_ALGOS",
    "PEER_CONTEXTS",
    "CQLSettings",
    "IQLSettings",
    "PeerConfig",
    "PeerRunConfig",
    "TD3BCSettings",
]

PEER_ALGOS = ("td3bc", "iql", "cql", "bc")
"""The peers: TD3+BC, IQL, CQL (TorchRL's ``TD3BCLoss``, ``IQLLoss``, ``CQLLoss``) and
behaviour cloning (``BCLoss``), the floor."""

PEER_CONTEXTS = ("none", "belief")
"""What a peer's policy sees: the state alone, or the state with the online belief
``(μ_b, log σ²_b)`` of the run's model, as the planned policy does."""


@dataclass
class TD3BCSettings:
    """TD3+BC (Fujimoto & Gu, 2021), as in TorchRL's ``sota-implementations/td3+bc``."""

    alpha: float = 2.5
    """λ's numerator: the actor maximises ``α / mean|Q| · Q − (π(s) − a)²``"""
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    policy_update_delay: int = 2
    """critic updates per actor (and target) update"""
    target_polyak: float = 0.995
    """the targets keep this share of themselves at each actor update"""

    def __post_init__(self) -> None:
        check_field(self, "alpha", self.alpha > 0, "> 0")
        check_field(self, "policy_update_delay", self.policy_update_delay >= 1, ">= 1")
        check_field(self, "target_polyak", 0 <= self.target_polyak < 1, "in [0, 1)")


@dataclass
class IQLSettings:
    """IQL (Kostrikov et al., 2022), as in TorchRL's ``sota-implementations/iql``."""

    expectile: float = 0.7
    temperature: float = 3.0
    """β of the advantage-weighted actor loss"""
    tau: float = 0.005
    """soft target update rate"""

    def __post_init__(self) -> None:
        check_field(self, "expectile", 0 < self.expectile < 1, "in (0, 1)")
        check_field(self, "temperature", self.temperature > 0, "> 0")
        check_field(self, "tau", 0 < self.tau <= 1, "in (0, 1]")


@dataclass
class CQLSettings:
    """CQL(H) with the Lagrange multiplier (Kumar et al., 2020), as in TorchRL's
    ``sota-implementations/cql`` offline config."""

    lagrange_thresh: float = 5.0
    """τ, the target of the conservative term"""
    num_random: int = 10
    """random and policy actions per state in the conservative term"""
    temperature: float = 1.0
    min_q_weight: float = 1.0
    bc_steps: int = 0
    """gradient steps at the start whose actor loss is behaviour cloning (the sota config
    uses 40% of its budget; 0: none)"""
    tau: float = 0.005

    def __post_init__(self) -> None:
        check_field(self, "num_random", self.num_random >= 1, ">= 1")
        check_field(self, "bc_steps", self.bc_steps >= 0, ">= 0")
        check_field(self, "tau", 0 < self.tau <= 1, "in (0, 1]")


@dataclass
class PeerConfig:
    """A peer's training and evaluation budget, its networks and each algorithm's settings."""

    gradient_steps: int = 20_000
    """gradient steps in all (one minibatch each)"""
    eval_every: int = 5_000
    """gradient steps between evaluations on the run's evaluation tasks (the last one is at
    ``gradient_steps``; the reported return is the last evaluation, never the best)"""
    batch_size: int = 256
    hidden: list[int] = field(default_factory=lambda: [256, 256])
    """hidden widths of the actor, the critics and IQL's value net (ReLU)"""
    lr: float = 3e-4
    """Adam's learning rate for every network"""
    bf16: bool | None = None
    """run the networks' passes under bfloat16 autocast (weights, Adam and targets stay fp32);
    None: where the device multiplies bf16 natively (:func:`~iwvi.planning.native_bf16`),
    as the planner's SAC does"""
    fit_model: bool = True
    """``context=belief`` on a run directory without a fitted model: fit the main job's
    plain VAE and β⁰ (its phases up to ``it1/penalty``, the same seeds) in
    ``<run_dir>/peers/model``; False: stop with an error instead"""
    td3bc: TD3BCSettings = field(default_factory=TD3BCSettings)
    iql: IQLSettings = field(default_factory=IQLSettings)
    cql: CQLSettings = field(default_factory=CQLSettings)

    def __post_init__(self) -> None:
        check_field(self, "gradient_steps", self.gradient_steps >= 1, ">= 1")
        check_field(self, "eval_every", self.eval_every >= 1, ">= 1")
        check_field(self, "batch_size", self.batch_size >= 2, ">= 2")
        check_field(self, "hidden", len(self.hidden) > 0 and min(self.hidden) > 0, "widths > 0")
        check_field(self, "lr", self.lr > 0, "> 0")


@dataclass
class PeerRunConfig(RunConfig):
    """A peer's run: the main job's config (which dataset, which evaluation tasks, which
    model gives the belief), the peer's algorithm and context, and its budget.

    ``run_dir`` is the main job's run directory; the peer writes to
    ``<run_dir>/peers/<algo>-<context>/``.
    """

    algo: str = "td3bc"
    """one of :data:`PEER_ALGOS`"""
    context: str = "none"
    """one of :data:`PEER_CONTEXTS`"""
    peer: PeerConfig = field(default_factory=PeerConfig)

    def __post_init__(self) -> None:
        check_field(self, "algo", self.algo in PEER_ALGOS, f"one of {PEER_ALGOS}")
        check_field(self, "context", self.context in PEER_CONTEXTS, f"one of {PEER_CONTEXTS}")
        super().__post_init__()

    @property
    def peer_name(self) -> str:
        """``<algo>-<context>``: the peer's folder under ``<run_dir>/peers/``."""
        return f"{self.algo}-{self.context}"
