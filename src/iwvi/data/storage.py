"""Reading and writing dataset directories safely: read-only, sizes checked, no pickles.

The directory layout is TensorDict's memmap layout (``meta.json`` per level, one raw
``<key>.memmap`` file per tensor, a sub-directory per nested TensorDict), so datasets stay
loadable with ``TensorDict.load_memmap``. The reader here is the library's own: it parses
only JSON, opens every file read-only, checks each file's size against ``meta.json`` before
reading it, and refuses any field that is not a plain tensor (pickled or other non-tensor
data is never opened). The writer saves into a temporary sibling directory and renames it
into place, so an interrupted save leaves no half-written dataset at ``path``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import torch
from tensordict import TensorDict

from iwvi.data.validate import DatasetError

__all__ = ["dataset_batch_size", "read_tensordict_dir", "write_dir_atomic"]

_META = "meta.json"
_TENSORDICT_TYPE = "<class 'tensordict._td.TensorDict'>"
_RESERVED = {"shape", "device", "_type", "_format_version", "_class"}
_DTYPES = {
    f"torch.{name}": getattr(torch, name)
    for name in (
        "float16",
        "bfloat16",
        "float32",
        "float64",
        "int8",
        "int16",
        "int32",
        "int64",
        "uint8",
        "bool",
    )
}


def _read_meta(directory: Path, where: str) -> dict:
    file = directory / _META
    if not file.is_file():
        raise DatasetError(
            f"dataset {where!r} has no {_META} ({str(directory)!r}): not a saved dataset, or a "
            "save that was interrupted by an older version; delete it and save it again"
        )
    try:
        meta = json.loads(file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DatasetError(f"dataset file {str(file)!r} is not valid JSON: {err}") from None
    if not isinstance(meta, dict) or meta.get("_type", _TENSORDICT_TYPE) != _TENSORDICT_TYPE:
        kind = meta.get("_type") if isinstance(meta, dict) else type(meta).__name__
        raise DatasetError(
            f"dataset {where!r} holds a {kind} ({str(file)!r}); expected a plain TensorDict"
        )
    return meta


def _shape(value, name: str) -> list[int]:
    if not isinstance(value, list) or not all(type(s) is int and s >= 0 for s in value):
        raise DatasetError(f"key {name!r} has shape {value!r} in {_META}; expected a list of ints")
    return value


def dataset_batch_size(path: str | Path) -> tuple[int, ...]:
    """The batch size recorded in a dataset directory's ``meta.json`` (no tensor is read).

    Example:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "ds"
        >>> _ = TensorDict({"x": torch.zeros(3, 4)}, batch_size=[3, 4]).memmap(path)
        >>> dataset_batch_size(path)
        (3, 4)
    """
    return tuple(_shape(_read_meta(Path(path), str(path)).get("shape"), "batch_size"))


def read_tensordict_dir(path: str | Path, prefix: str = "") -> TensorDict:
    """Reads a TensorDict memmap directory into memory, read-only, checking every size first.

    Raises :class:`~iwvi.data.DatasetError` naming the key for a missing file, a file whose
    size differs from ``shape`` × ``dtype`` in ``meta.json`` (both sizes given), or a field
    that is not a plain tensor (pickled data is never opened). No file is written or grown.

    Example:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "ds"
        >>> _ = TensorDict({"x": torch.arange(6.0).view(3, 2)}, batch_size=[3]).memmap(path)
        >>> read_tensordict_dir(path)["x"][2]
        tensor([4., 5.])
        >>> _ = (path / "x.memmap").write_bytes(b"")
        >>> read_tensordict_dir(path)
        Traceback (most recent call last):
        ...
        iwvi.data.validate.DatasetError: key 'x': file '...x.memmap' has 0 bytes; expected 24 bytes (shape [3, 2] of torch.float32 in meta.json)
    """
    directory = Path(path)
    meta = _read_meta(directory, prefix or str(directory))
    batch_size = _shape(meta.get("shape"), f"{prefix or 'dataset'} batch_size")
    entries = {}
    for key, entry in meta.items():
        if key in _RESERVED:
            continue
        name = f"{prefix}/{key}" if prefix else key
        if not isinstance(key, str) or key in ("", ".", "..") or Path(key).name != key:
            raise DatasetError(f"key {name!r} in {_META} is not a plain name")
        if isinstance(entry, dict) and entry.get("type") == "TensorDict":
            entries[key] = read_tensordict_dir(directory / key, name)
        elif isinstance(entry, dict) and "dtype" in entry and not entry.get("is_nested", False):
            entries[key] = _read_tensor(directory / f"{key}.memmap", entry, name)
        else:
            kind = entry.get("type", entry) if isinstance(entry, dict) else entry
            raise DatasetError(
                f"key {name!r} is not a plain tensor ({kind!r} in {_META}); datasets hold "
                "tensors only, and pickled or other non-tensor fields are refused unread"
            )
    try:
        return TensorDict(entries, batch_size=batch_size)
    except (RuntimeError, ValueError) as err:
        raise DatasetError(f"dataset {prefix or str(directory)!r}: {err}") from None


def _read_tensor(file: Path, entry: dict, name: str) -> torch.Tensor:
    dtype = _DTYPES.get(entry["dtype"])
    if dtype is None:
        raise DatasetError(
            f"key {name!r} has dtype {entry['dtype']!r}; expected one of {sorted(_DTYPES)}"
        )
    shape = _shape(entry.get("shape"), name)
    expected = math.prod(shape) * dtype.itemsize
    described = f"(shape {shape} of {entry['dtype']} in {_META})"
    if not file.is_file():
        raise DatasetError(
            f"key {name!r}: file {str(file)!r} is missing; expected {expected} bytes {described}"
        )
    size = file.stat().st_size
    if size != expected:
        raise DatasetError(
            f"key {name!r}: file {str(file)!r} has {size} bytes; expected {expected} bytes "
            f"{described}"
        )
    buffer = bytearray(expected)
    with open(file, "rb") as f:
        read = f.readinto(buffer)
    if read != expected:  # the file shrank while being read
        raise DatasetError(f"key {name!r}: read {read} bytes of {str(file)!r}; expected {expected}")
    if expected == 0:
        return torch.empty(shape, dtype=dtype)
    return torch.frombuffer(buffer, dtype=dtype).view(shape)


def write_dir_atomic(path: str | Path, write: Callable[[Path], None], overwrite: bool) -> Path:
    """Runs ``write(tmp)`` on a fresh temporary sibling of ``path``, then renames it to ``path``.

    An interrupted ``write`` leaves ``path`` as it was (absent, or the earlier copy); the
    temporary directories of saves whose process died are removed by the next save to
    ``path``. An existing ``path`` raises ``FileExistsError`` unless ``overwrite``.

    Example:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "ds"
        >>> _ = write_dir_atomic(path, lambda d: (d / "a.txt").write_text("1"), overwrite=False)
        >>> sorted(p.name for p in path.parent.iterdir())
        ['ds']
    """
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(
            f"dataset path {str(path)!r} already exists; choose another path or pass overwrite=True"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_abandoned(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.saving-{os.getpid()}-", dir=path.parent))
    try:
        write(tmp)
        if path.exists():  # overwrite: move the earlier copy aside, then drop it
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-{os.getpid()}-", dir=path.parent))
            os.replace(path, old / path.name)
            os.rename(tmp, path)
            shutil.rmtree(old)
        else:
            os.rename(tmp, path)
    except OSError as err:
        shutil.rmtree(tmp, ignore_errors=True)
        if path.exists() and not overwrite:  # another process saved it meanwhile
            raise FileExistsError(
                f"dataset path {str(path)!r} was created by another process while saving"
            ) from err
        raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def _remove_abandoned(path: Path) -> None:
    """Removes temporary directories of earlier saves to ``path`` whose process is gone."""
    start = f".{path.name}."
    for stale in path.parent.iterdir():
        if not stale.name.startswith(start) or not stale.is_dir():
            continue
        kind, _, rest = stale.name[len(start) :].partition("-")
        pid = rest.split("-", 1)[0]
        if kind not in ("saving", "old") or not pid.isdigit():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(stale, ignore_errors=True)
        except PermissionError:  # alive, another user's
            pass
