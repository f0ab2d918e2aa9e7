"""Every hyperparameter of the SAC planner (the paper's Sect. IV-A defaults)."""

from __future__ import annotations

from dataclasses import dataclass

from iwvi.utils.checks import check_field

__all__ = ["COMPILE_MIN_UPDATES", "WARM_START_MODES", "SACConfig"]

WARM_START_MODES = ("warm", "warm_optimizer", "cold_critic")
"""What a warm start copies: the networks; the networks and Adam's state; the actor only."""

COMPILE_MIN_UPDATES = 20_000
"""Updates a phase must take for ``SACConfig(compile=None)`` to compile the fused pass."""


@dataclass
class SACConfig:
    """Every SAC hyperparameter, with the reference implementation's value as default.

    Example:
        >>> SACConfig(total_transitions=2_000, warmup_transitions=500).buffer_capacity
        2000
        >>> SACConfig(batch_size=0)
        Traceback (most recent call last):
        ...
        ValueError: SACConfig: batch_size=0; expected > 0
    """

    hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of the actor and of each Q-network (ReLU MLPs)."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 3e-4
    """Adam learning rate of the twin Q-networks."""
    tau: float = 0.005
    """Polyak rate of the target Q-networks (``SoftUpdate``): target ← (1-τ)·target + τ·online."""
    alpha: float = 0.2
    """Fixed entropy temperature (not learned)."""
    batch_size: int = 256
    """Transitions per gradient update."""
    utd_ratio: int = 1
    """Gradient updates per collected transition (each ``env.step`` of a batch-``B`` env
    collects ``B`` transitions and is followed by ``B × utd_ratio`` updates)."""
    warmup_transitions: int = 10_000
    """Transitions collected with uniformly random actions before the first update."""
    total_transitions: int = 100_000
    """Transitions collected by :meth:`SACPlanner.train` (warm-up included)."""
    buffer_size: int | None = None
    """Replay capacity in transitions; ``None``: ``total_transitions`` (nothing is evicted)."""
    num_envs: int | None = None
    """Parallel envs ``B`` (the env's batch size); ``None``: read from the env."""
    update: str = "fused"
    """``"fused"``: hand-written gradients (same losses and grads as ``SACLoss``), fused Adam;
    ``"sacloss"``: the reference TorchRL ``SACLoss`` + autograd + Adam."""
    bf16: bool | None = None
    """Fused update only (``"sacloss"`` stays float32): hidden-layer matmuls in bfloat16 with
    float32 master weights, input layer, heads, losses and Adam. ``None`` (default): bfloat16
    where the device multiplies it natively (:func:`~iwvi.planning.native_bf16`: AMX or
    AVX512-BF16 CPUs, ≈1.35× faster there; a CPU without them emulates it, ≈3× slower than
    float32), else float32. ``False`` reproduces ``SACLoss``'s float32 gradients to rounding."""
    log_interval: int = 1_000
    """Transitions between two logging points (one host sync each)."""
    check_every: int | None = 5_000
    """Transitions between two checks of the objective J (best-iterate selection), used only
    when the planner is given an :class:`~iwvi.planning.ObjectiveEstimator`; ``0``/``None``:
    no checks (the planner returns its last iterate, as before)."""
    check_patience: int = 0
    """With objective checks: end the phase once this many checks in a row have not beaten
    the best one (it returns the best); ``0``: always the full budget."""
    warm_start: str = "warm"
    """What a warm start (``init_state``, :meth:`SACPlanner.warm_start`) copies: ``"warm"``
    actor, critics and targets (fresh Adam); ``"warm_optimizer"`` the same and Adam's state
    (needs a :meth:`SACPlanner.warm_start_state`); ``"cold_critic"`` the actor only (fresh
    critics and targets)."""
    angle_features: bool = False
    """Actor and critics read the angle columns of the observation as ``(sin, cos)`` plus a
    bounded unwrapped angle (:class:`~iwvi.planning.ObservationFeatures`); off: raw."""
    angle_turns: float = 2.0
    """Full turns each way the bounded angle feature resolves (``angle_features`` only)."""
    actor_std: str = "softplus"
    """The actor's std: ``"softplus"`` (``softplus(x + b) + 0.01``, 1 at x = 0, TorchRL's
    biased softplus) or ``"exp_clamp"`` (``exp(clamp(x, -20, 2))``, the authors' SAC)."""
    init: str = "default"
    """Initialisation of actor and critics: ``"default"`` (PyTorch's) or ``"xavier"``
    (Xavier-uniform weights, zero biases, the authors' SAC)."""
    compile: bool | None = None
    """Fused update on the CPU only: compile its gradient pass once with ``torch.compile``
    (inductor fuses the elementwise ops and casts between the matmuls; docs/performance.md,
    "Compiled update"). ``None`` (default): compile a bfloat16 pass (float32 gained little or
    lost on the CPUs measured) of a phase of at least :data:`COMPILE_MIN_UPDATES` updates, so
    that the seconds of compiling pay, where a C++ compiler is on ``PATH``; ``True``: always;
    ``False``: eager. A run's results change only within the rounding of its precision."""
    cuda_graph: bool = True
    """On a CUDA device, the fused update (joint order) is captured once as a CUDA graph and
    replayed for every later update: no kernel launches from Python, no host sync. Off, or
    on another device, every update runs eagerly."""
    update_order: str = "joint"
    """``"joint"``: actor and critic gradients of one batch from the same networks, one
    Adam step (``SACLoss``'s); ``"critic_first"``: the critics step first and the actor's
    loss is computed with the updated critics (the authors' SAC)."""

    real_ratio: float = 0.0
    """Fraction of every gradient step's batch drawn from the real transitions the planner is
    given (the offline data with their prefix beliefs, :func:`~iwvi.envs.offline_transitions`),
    the rest from the replay of simulated ones; ``round(real_ratio × batch_size)`` each."""
    bc_alpha: float | None = None
    """Behaviour regularisation on the real rows of every batch (needs ``real_ratio > 0``):
    the actor's loss adds ``mean|Q(s, a)| / bc_alpha · ‖π̄(s) − a‖²`` there, the balance of
    TD3+BC (Fujimoto & Gu, 2021, whose α is 2.5), with ``π̄`` the actor's deterministic
    action; ``None``: SAC's actor loss alone (docs/concepts.md, "A model that knows where it
    is wrong")."""

    def __post_init__(self) -> None:
        positive = ("actor_lr", "critic_lr", "alpha", "batch_size", "utd_ratio")
        for name in (*positive, "total_transitions", "log_interval"):
            check_field(self, name, getattr(self, name) > 0, "> 0")
        check_field(
            self, "hidden", len(self.hidden) > 0 and min(self.hidden) > 0, "positive widths"
        )
        check_field(self, "tau", 0 < self.tau <= 1, "in (0, 1]")
        check_field(
            self,
            "real_ratio",
            0 <= self.real_ratio < 1 and self.real_batch < self.batch_size,
            "in [0, 1), leaving simulated transitions in every batch",
        )
        if self.bc_alpha is not None:
            check_field(self, "bc_alpha", self.bc_alpha > 0, "> 0 or None")
            check_field(self, "bc_alpha", self.real_batch > 0, "None unless real_ratio > 0")
        check_field(self, "warmup_transitions", self.warmup_transitions >= 0, ">= 0")
        if self.buffer_size is not None:
            check_field(self, "buffer_size", self.buffer_size >= self.batch_size, ">= batch_size")
        if self.num_envs is not None:
            check_field(self, "num_envs", self.num_envs > 0, "> 0")
        check_field(self, "update", self.update in ("fused", "sacloss"), "'fused' or 'sacloss'")
        check_field(
            self, "check_every", self.check_every is None or self.check_every >= 0, ">= 0 or None"
        )
        check_field(self, "check_patience", self.check_patience >= 0, ">= 0")
        modes = " | ".join(repr(m) for m in WARM_START_MODES)
        check_field(self, "warm_start", self.warm_start in WARM_START_MODES, modes)
        check_field(self, "angle_turns", self.angle_turns > 0, "> 0")
        stds, inits, orders = (
            ("softplus", "exp_clamp"),
            ("default", "xavier"),
            ("joint", "critic_first"),
        )
        check_field(self, "actor_std", self.actor_std in stds, f"one of {stds}")
        check_field(self, "init", self.init in inits, f"one of {inits}")
        check_field(self, "update_order", self.update_order in orders, f"one of {orders}")

    @property
    def buffer_capacity(self) -> int:
        """Replay capacity actually used."""
        return self.buffer_size if self.buffer_size is not None else self.total_transitions

    @property
    def num_updates(self) -> int:
        """Gradient updates of a full phase: ``utd_ratio`` per transition after the warm-up.

        Example:
            >>> SACConfig(total_transitions=30_000, warmup_transitions=10_000).num_updates
            20000
        """
        return max(self.total_transitions - self.warmup_transitions, 0) * self.utd_ratio

    @property
    def real_batch(self) -> int:
        """Real transitions in each gradient step's batch.

        Example:
            >>> SACConfig(batch_size=256, real_ratio=0.5).real_batch
            128
        """
        return round(self.real_ratio * self.batch_size)
