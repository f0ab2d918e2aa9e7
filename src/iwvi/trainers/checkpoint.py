"""Atomic, checksummed checkpoints: a corrupted or truncated file is detected, never loaded."""

from __future__ import annotations

import hashlib
import io
import os
import tempfile
from pathlib import Path
from typing import Any

import torch

__all__ = ["CheckpointError", "ensure_writable_dir", "load_checkpoint", "save_checkpoint"]


class CheckpointError(RuntimeError):
    """A checkpoint is missing its checksum, corrupted, truncated or unreadable."""


def _digest(payload: bytes) -> str:
    return hashlib.sha256(payload).hexdigest()


def save_checkpoint(state: dict[str, Any], path: str | Path) -> Path:
    """Writes ``state`` with ``torch.save`` to ``path`` atomically, with a SHA-256 sidecar.

    The bytes go to a temporary file that replaces ``path`` only once fully written, so a
    kill mid-write leaves the previous checkpoint intact.

    Example:
        >>> import tempfile
        >>> p = Path(tempfile.mkdtemp()) / "ckpt.pt"
        >>> _ = save_checkpoint({"step": 3}, p)
        >>> load_checkpoint(p)["step"]
        3
    """
    path = Path(path)
    buffer = io.BytesIO()
    torch.save(state, buffer)
    payload = buffer.getvalue()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        for target, data in ((path, payload), (_sidecar(path), _digest(payload).encode())):
            _write_atomic(target, data)
    except OSError as err:
        raise _reworded(
            err,
            f"could not write the checkpoint {str(path)!r} ({err.strerror or err}); "
            "check that the run directory is writable and the disk is not full",
        ) from err
    return path


def _write_atomic(target: Path, data: bytes) -> None:
    """``data`` to a temporary file, synced, then renamed over ``target``; on failure the
    temporary file is removed and ``target`` keeps its previous content."""
    tmp = target.with_name(target.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise


def ensure_writable_dir(path: str | Path) -> Path:
    """Creates ``path`` if needed and checks that files can be written there, or raises an
    ``OSError`` naming it, so that a run fails before any work rather than at its first
    checkpoint.

    Example:
        >>> import tempfile
        >>> blocker = Path(tempfile.mkdtemp()) / "a_file"
        >>> _ = blocker.write_text("")
        >>> ensure_writable_dir(blocker / "run")
        Traceback (most recent call last):
        ...
        NotADirectoryError: [Errno 20] run directory '...a_file/run' is not writable (Not a directory); choose another run_dir
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".write_test"):
            pass
    except OSError as err:
        raise _reworded(
            err,
            f"run directory {str(path)!r} is not writable ({err.strerror or err}); "
            "choose another run_dir",
        ) from err
    return path


def _reworded(err: OSError, message: str) -> OSError:
    """The same kind of ``OSError`` (same errno) with a message that names the path."""
    return OSError(err.errno, message) if err.errno is not None else OSError(message)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Reads a checkpoint written by :func:`save_checkpoint`, verifying its checksum first."""
    path = Path(path)
    sidecar = _sidecar(path)
    if not path.is_file() or not sidecar.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} or its checksum file is missing")
    payload = path.read_bytes()
    expected = sidecar.read_text().strip()
    if _digest(payload) != expected:
        raise CheckpointError(
            f"checkpoint {str(path)!r} is corrupted or truncated (SHA-256 mismatch); "
            "delete it to start the run afresh, or restore it from a copy"
        )
    try:
        return torch.load(io.BytesIO(payload), weights_only=False)
    except Exception as err:
        raise CheckpointError(f"checkpoint {str(path)!r} could not be read: {err}") from err


def _sidecar(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")
