"""Atomic checkpoints that carry their own checksum and hold data only, never code.

A checkpoint file is one header line, ``iwvi-checkpoint/1 sha256=<64 hex digits>\\n``,
followed by the ``torch.save`` bytes of the state. It is written to a temporary file, synced
and renamed over the previous one in a single step, so a kill at any instant leaves either
the previous checkpoint or the new one, each with the digest that checks it. Loading verifies
the digest before anything is parsed, then reads with ``torch.load(weights_only=True)``:
tensors, numbers, strings, ``None``, lists, tuples and dicts only, so a planted file cannot
run code. Files of the earlier two-file format (a plain ``torch.save`` file beside a
``.sha256`` file) are still read, with the same checks.
"""

from __future__ import annotations

import hashlib
import io
import os
import pickle
import tempfile
from collections import OrderedDict
from pathlib import Path
from typing import Any

import torch

__all__ = ["CheckpointError", "ensure_writable_dir", "load_checkpoint", "save_checkpoint"]

_MAGIC = b"iwvi-checkpoint/1 sha256="
_DIGEST_CHARS = 64
_HEADER_SIZE = len(_MAGIC) + _DIGEST_CHARS + 1  # the digest and a newline
_SCALARS = (bool, int, float, str, type(None))
_TENSORS = (torch.Tensor, torch.nn.Parameter)
_STORABLE = "tensors, numbers, strings, None, lists, tuples and dicts"


class CheckpointError(RuntimeError):
    """A checkpoint is missing, corrupted, truncated, of an unknown format, or holds
    something other than data."""


def _digest(payload: bytes) -> str:
    return hashlib.sha256(payload).hexdigest()


def save_checkpoint(state: dict[str, Any], path: str | Path) -> Path:
    """Writes ``state`` to ``path`` atomically, its SHA-256 digest inside the same file.

    ``state`` may hold only tensors, ``bool``/``int``/``float``/``str``/``None``, lists,
    tuples and dicts (what :func:`load_checkpoint` reads with ``weights_only=True``); any
    other value raises a ``TypeError`` naming its key before anything is written.

    Example:
        >>> import tempfile
        >>> p = Path(tempfile.mkdtemp()) / "ckpt.pt"
        >>> _ = save_checkpoint({"step": 3, "w": torch.ones(2)}, p)
        >>> load_checkpoint(p)["step"]
        3
        >>> save_checkpoint({"results": {"n": range(3)}}, p)
        Traceback (most recent call last):
        ...
        TypeError: checkpoint value 'results/n' is a builtins.range; ...
    """
    path = Path(path)
    _check_storable(state, "")
    buffer = io.BytesIO()
    torch.save(state, buffer)
    payload = buffer.getvalue()
    header = _MAGIC + _digest(payload).encode() + b"\n"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _write_atomic(path, header + payload)
        _sidecar(path).unlink(missing_ok=True)  # of an earlier-format checkpoint: now stale
    except OSError as err:
        raise _reworded(
            err,
            f"could not write the checkpoint {str(path)!r} ({err.strerror or err}); "
            "check that the run directory is writable and the disk is not full",
        ) from err
    return path


def _check_storable(value: Any, where: str) -> None:
    """Raises a ``TypeError`` naming the first value ``weights_only`` loading would refuse."""
    if type(value) in (dict, OrderedDict):
        for key, item in value.items():
            name = f"{where}/{key}" if where else str(key)
            if type(key) not in (str, int):
                raise TypeError(f"checkpoint key {name!r} is a {type(key).__name__}; expected str")
            _check_storable(item, name)
    elif type(value) in (list, tuple):
        for i, item in enumerate(value):
            _check_storable(item, f"{where}[{i}]")
    elif type(value) not in _SCALARS + _TENSORS:
        kind = f"{type(value).__module__}.{type(value).__qualname__}"
        raise TypeError(
            f"checkpoint value {where!r} is a {kind}; a checkpoint stores only {_STORABLE} "
            "(it is read with torch.load(weights_only=True)); convert it to one of those"
        )


def _write_atomic(target: Path, data: bytes) -> None:
    """``data`` to a temporary file, synced, then renamed over ``target`` (and the rename
    synced); on failure the temporary file is removed and ``target`` is unchanged."""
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
    directory = os.open(target.parent, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)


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


def load_checkpoint(
    path: str | Path, map_location: str | torch.device | None = None
) -> dict[str, Any]:
    """Reads a checkpoint written by :func:`save_checkpoint`, verifying its digest first.

    Only data is read (``torch.load(weights_only=True)``); a file that holds anything else,
    fails its digest or is truncated raises :class:`CheckpointError` and nothing in it runs.
    ``map_location`` is passed to ``torch.load``.

    Example:
        >>> import tempfile
        >>> p = save_checkpoint({"step": 3}, Path(tempfile.mkdtemp()) / "ckpt.pt")
        >>> _ = p.write_bytes(p.read_bytes()[:-5])
        >>> load_checkpoint(p)
        Traceback (most recent call last):
        ...
        iwvi.trainers.checkpoint.CheckpointError: checkpoint '...ckpt.pt' is corrupted or truncated (SHA-256 mismatch); ...
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {str(path)!r} is missing")
    data = path.read_bytes()
    if data.startswith(_MAGIC) or _MAGIC.startswith(data):  # whole, or cut inside the header
        expected = data[len(_MAGIC) : _HEADER_SIZE - 1].decode("ascii", errors="replace")
        payload = data[_HEADER_SIZE:]
        intact = len(data) >= _HEADER_SIZE and data[_HEADER_SIZE - 1 : _HEADER_SIZE] == b"\n"
    elif _sidecar(path).is_file():  # the earlier format: payload and digest in two files
        expected, payload, intact = _sidecar(path).read_text().strip(), data, True
    else:
        raise CheckpointError(
            f"checkpoint {str(path)!r} is not an iwvi checkpoint (no 'iwvi-checkpoint' "
            "header and no checksum file); delete it to start the run afresh"
        )
    if not intact or _digest(payload) != expected:
        raise CheckpointError(
            f"checkpoint {str(path)!r} is corrupted or truncated (SHA-256 mismatch); "
            "delete it to start the run afresh, or restore it from a copy"
        )
    try:
        return torch.load(io.BytesIO(payload), map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:  # what weights_only refuses: code, classes
        raise CheckpointError(
            f"checkpoint {str(path)!r} was refused: it holds something other than "
            f"{_STORABLE}, and nothing in it was run ({_refusal(err)})"
        ) from err
    except Exception as err:
        raise CheckpointError(f"checkpoint {str(path)!r} could not be read: {err}") from err


def _sidecar(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def _refusal(err: Exception) -> str:
    """The line of torch's ``weights_only`` refusal that names what was refused."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    named = [line for line in lines if "Unsupported" in line or "GLOBAL" in line]
    return (named or lines or [type(err).__name__])[0].split(". Please")[0]
