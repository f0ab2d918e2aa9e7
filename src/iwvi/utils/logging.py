"""TorchRL loggers for runs, wrapped so that a failing logger never kills training."""

from __future__ import annotations

import os
import secrets
import string
import warnings
from pathlib import Path

from torchrl.record.loggers import Logger
from torchrl.record.loggers.csv import CSVLogger

__all__ = ["WANDB_ID_FILE", "SafeLogger", "make_logger", "summary_scalars"]

WANDB_ID_FILE = "wandb/run_id"
"""Where, under the run directory, the wandb run id is kept (a resumed run reuses it)."""


class SafeLogger:
    """Forwards to a ``torchrl.record.loggers.Logger``; an exception there becomes a warning.

    After ``max_failures`` failures the logger is switched off (one last warning says so), so
    a wandb outage or a full disk costs the run its dashboard, not its results.

    Example:
        >>> class Broken:
        ...     def log_scalar(self, *a, **k):
        ...         raise OSError("no space left")
        >>> import warnings
        >>> with warnings.catch_warnings(record=True) as caught:
        ...     warnings.simplefilter("always")
        ...     SafeLogger(Broken()).log_scalar("x", 1.0, step=0)
        >>> "no space left" in str(caught[0].message)
        True
    """

    def __init__(self, logger: Logger, max_failures: int = 10) -> None:
        self.logger, self.max_failures, self.failures = logger, max_failures, 0

    @property
    def experiment(self):
        return getattr(self.logger, "experiment", None)

    def _call(self, method: str, *args, **kwargs) -> None:
        if self.logger is None:
            return
        try:
            getattr(self.logger, method)(*args, **kwargs)
        except Exception as err:  # a logger must never stop training
            self.failures += 1
            warnings.warn(f"logger {method} failed ({type(err).__name__}: {err})", stacklevel=3)
            if self.failures >= self.max_failures:
                warnings.warn("logger disabled after repeated failures", stacklevel=3)
                self.logger = None

    def log_scalar(self, name: str, value: float, step: int | None = None) -> None:
        self._call("log_scalar", name, value, step=step)

    def log_hparams(self, cfg) -> None:
        self._call("log_hparams", cfg)

    def log_summary(self, values: dict[str, float]) -> None:
        """Sets the run's summary scalars: wandb's run summary (one number per key, shown in
        the runs table), or one point per key at step 0 on other backends (CSV).

        Example:
            >>> class Recorder:
            ...     def log_scalar(self, name, value, step=None):
            ...         print(name, value, step)
            >>> SafeLogger(Recorder()).log_summary({"bounds/random": -80.0})
            bounds/random -80.0 0
        """
        summary = getattr(self.experiment, "summary", None)
        if summary is None or not hasattr(summary, "update"):
            for name, value in values.items():
                self.log_scalar(name, value, step=0)
            return
        try:
            summary.update(dict(values))
        except Exception as err:
            self.failures += 1
            warnings.warn(f"logger summary failed ({type(err).__name__}: {err})", stacklevel=2)

    def log_image(self, name: str, path: str | Path, step: int | None = None) -> None:
        """Logs a saved PNG where the backend supports images (wandb); CSV keeps the file."""
        experiment = self.experiment
        if experiment is None or not hasattr(experiment, "log"):
            return

        def log() -> None:
            import wandb

            # no global ``step``: torchrl's WandbLogger keys each metric group by its own step
            experiment.log({name: wandb.Image(str(path)), "figures/phase": step})

        try:
            log()
        except Exception as err:
            self.failures += 1
            warnings.warn(f"logger image failed ({type(err).__name__}: {err})", stacklevel=2)


def make_logger(
    backend: str,
    run_dir: str | Path,
    exp_name: str,
    project: str = "iwvi",
    mode: str = "offline",
    resume: bool = False,
) -> SafeLogger | None:
    """``wandb`` (offline by default: no network, no account), ``csv`` or ``none``.

    The wandb run's id is kept in ``<run_dir>/wandb/run_id`` (:data:`WANDB_ID_FILE`). With
    ``resume=True`` a saved id is reused, so a resumed job continues the same wandb run (offline,
    each process writes its own ``offline-run-*-<id>`` directory, and ``wandb sync`` appends
    them to that one run); otherwise a new id is drawn and saved.

    Example:
        >>> import tempfile
        >>> make_logger("none", tempfile.mkdtemp(), "joint_pendulum_seed0") is None
        True
    """
    run_dir = Path(run_dir)
    if backend == "none":
        return None
    if backend == "csv":
        return SafeLogger(CSVLogger(exp_name, log_dir=str(run_dir / "logs")))
    if backend == "wandb":
        from torchrl.record.loggers.wandb import WandbLogger

        mode = os.environ.get("WANDB_MODE", mode)
        (run_dir / "wandb").mkdir(parents=True, exist_ok=True)
        try:
            logger = WandbLogger(
                exp_name,
                save_dir=str(run_dir),
                id=_wandb_run_id(run_dir / WANDB_ID_FILE, resume),
                project=project,
                offline=mode == "offline",
                mode=mode,
            )
        except Exception as err:  # fall back to CSV rather than not running
            warnings.warn(f"wandb logger unavailable ({err}); logging to CSV instead", stacklevel=2)
            return SafeLogger(CSVLogger(exp_name, log_dir=str(run_dir / "logs")))
        return SafeLogger(logger)
    raise ValueError(f"logger.backend={backend!r}; expected wandb, csv or none")


def _wandb_run_id(path: Path, resume: bool) -> str:
    if resume and path.is_file():
        saved = path.read_text().strip()
        if saved:
            return saved
    alphabet = string.ascii_lowercase + string.digits  # wandb's own id alphabet
    run_id = "".join(secrets.choice(alphabet) for _ in range(8))
    path.write_text(run_id + "\n")
    return run_id


def summary_scalars(results: dict) -> dict[str, float]:
    """The numbers that sum a run up, from its ``results.json`` dict: ``bounds/<name>`` (the
    random and oracle bounds), ``two_stage_return``, ``joint_return``,
    ``paired_difference`` (joint − two-stage, with ``paired_difference_stderr``). The
    iterations' ``it<k>/eval/return`` are logged as they come and are in wandb's summary anyway.

    Example:
        >>> results = {
        ...     "bounds": {"random": {"mean": -83.7}},
        ...     "iterations": {"1": {"eval": {"mean": -74.8}}, "2": {"eval": {"mean": -9.4}}},
        ...     "two_stage_return": -74.8,
        ...     "joint_return": -9.4,
        ...     "paired_difference": {"mean": 65.4, "stderr": 0.5},
        ... }
        >>> summary_scalars(results)  # doctest: +NORMALIZE_WHITESPACE
        {'bounds/random': -83.7, 'two_stage_return': -74.8, 'joint_return': -9.4,
         'paired_difference': 65.4, 'paired_difference_stderr': 0.5}
    """
    out = {f"bounds/{name}": float(b["mean"]) for name, b in results.get("bounds", {}).items()}
    for key in ("two_stage_return", "joint_return"):
        if key in results:
            out[key] = float(results[key])
    if "paired_difference" in results:
        out["paired_difference"] = float(results["paired_difference"]["mean"])
        out["paired_difference_stderr"] = float(results["paired_difference"]["stderr"])
    return out
