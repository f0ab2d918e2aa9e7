"""One run per run directory: an exclusive ``flock`` held for the run's life."""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

__all__ = ["LOCK_FILE", "RunLock", "RunLockedError"]

LOCK_FILE = ".run.lock"
"""The lock file inside the run directory; it stays after the run, unlocked."""


class RunLockedError(RuntimeError):
    """Another process holds the run directory's lock."""


class RunLock:
    """Context manager: holds an exclusive lock on ``run_dir`` while the block runs.

    The lock is ``fcntl.flock`` on ``run_dir/.run.lock``, so the operating system releases it
    when the holder exits in any way, ``kill -9`` included; a stale lock file never blocks a
    rerun. The holder writes its pid into the file, and a second run on the same directory
    stops at once with :class:`RunLockedError` naming that pid. ``run_dir`` is created if
    needed. Not re-entrant: a second ``RunLock`` on the same directory fails even in the same
    process.

    Example:
        >>> import tempfile
        >>> run_dir = tempfile.mkdtemp()
        >>> with RunLock(run_dir) as lock:
        ...     RunLock(run_dir).__enter__()
        Traceback (most recent call last):
        ...
        iwvi.utils.runlock.RunLockedError: run_dir '...' is in use by another run (pid ...); ...
        >>> with RunLock(run_dir):  # released on leaving the block
        ...     pass
    """

    def __init__(self, run_dir: str | Path) -> None:
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / LOCK_FILE
        self._fd: int | None = None

    def __enter__(self) -> RunLock:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode("ascii", errors="replace").strip() or "unknown"
            os.close(fd)
            raise RunLockedError(
                f"run_dir {str(self.run_dir)!r} is in use by another run (pid {holder}); "
                "wait for it to finish, stop it, or choose another run_dir"
            ) from None
        except OSError:
            os.close(fd)
            raise
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def __exit__(self, *exc_info) -> None:
        if self._fd is not None:
            os.ftruncate(self._fd, 0)  # no pid of a finished run stays in the file
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None
