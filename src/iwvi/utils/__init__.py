"""Run plumbing: loggers that never stop training."""

from iwvi.utils.logging import SafeLogger, make_logger, summary_scalars

__all__ = ["SafeLogger", "make_logger", "summary_scalars"]
