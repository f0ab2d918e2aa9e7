"""TorchRL loggers for runs, wrapped so that a failing logger never kills training."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

from torchrl.record.loggers import Logger
from torchrl.record.loggers.csv import CSVLogger

__all__ = ["SafeLogger", "make_logger"]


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
    backend: str, run_dir: str | Path, exp_name: str, project: str = "iwvi", mode: str = "offline"
) -> SafeLogger | None:
    """``wandb`` (offline by default: no network, no account), ``csv`` or ``none``."""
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
                project=project,
                offline=mode == "offline",
                mode=mode,
            )
        except Exception as err:  # fall back to CSV rather than not running
            warnings.warn(f"wandb logger unavailable ({err}); logging to CSV instead", stacklevel=2)
            return SafeLogger(CSVLogger(exp_name, log_dir=str(run_dir / "logs")))
        return SafeLogger(logger)
    raise ValueError(f"logger.backend={backend!r}; expected wandb, csv or none")
