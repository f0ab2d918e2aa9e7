"""Run plumbing: loggers that never stop training."""

from iwvi.utils.logging import SafeLogger, make_logger

__all__ = ["SafeLogger", "make_logger"]
