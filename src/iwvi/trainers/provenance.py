"""Where a run's numbers come from: the code's commit, the resolved config, the command line,
the package versions and the machine, recorded in ``results.json`` at every start.

Example:
    >>> from iwvi.config import RunConfig
    >>> record = describe_start(RunConfig(), argv=["recipes/joint_opt.py", "seed=3"])
    >>> sorted(record)  # doctest: +NORMALIZE_WHITESPACE
    ['command', 'commit', 'config', 'dirty', 'machine', 'packages', 'started']
    >>> record["command"], record["config"]["seed"]
    ('recipes/joint_opt.py seed=3', 0)
"""

from __future__ import annotations

import dataclasses
import datetime
import importlib.metadata
import json
import shlex
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from iwvi.trainers.machine import describe_machine

__all__ = [
    "PACKAGES",
    "describe_start",
    "git_state",
    "package_versions",
    "record_start",
    "record_start_file",
]

PACKAGES = ("iwvi", "torch", "tensordict", "torchrl", "gymnasium", "numpy", "hydra-core", "mujoco")
"""The distributions whose versions a run records (absent ones are left out)."""

SOURCE = Path(__file__).resolve().parents[3]
"""The checkout this package is imported from (a git work tree when installed editable)."""


def git_state(path: Path = SOURCE) -> tuple[str | None, bool | None]:
    """``(commit, dirty)`` of the git work tree at ``path``: the ``HEAD`` commit and whether
    tracked files differ from it; ``(None, None)`` outside a work tree or without git.

    Example:
        >>> git_state(Path("/"))
        (None, None)
    """

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(path), *args], capture_output=True, text=True, check=True, timeout=10
        ).stdout.strip()

    try:
        if git("rev-parse", "--show-toplevel") != str(path.resolve()):
            return None, None  # path is not the top of its own work tree
        commit = git("rev-parse", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return None, None
    return commit, dirty


def package_versions(names: Sequence[str] = PACKAGES) -> dict[str, str]:
    """The installed version of each of ``names`` that is installed.

    Example:
        >>> "torch" in package_versions(["torch", "no-such-distribution"])
        True
    """
    versions = {}
    for name in names:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return versions


def describe_start(config: Any, argv: Sequence[str] | None = None) -> dict[str, Any]:
    """One start of a run: UTC time, commit and dirty flag, the command line, the config (a
    dataclass, as a dict), package versions and :func:`~iwvi.trainers.machine.describe_machine`."""
    commit, dirty = git_state()
    return {
        "started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "commit": commit,
        "dirty": dirty,
        "command": shlex.join(sys.argv if argv is None else argv),
        "config": dataclasses.asdict(config) if dataclasses.is_dataclass(config) else config,
        "packages": package_versions(),
        "machine": describe_machine(),
    }


def record_start(results: dict[str, Any], config: Any) -> None:
    """Writes :func:`describe_start` into ``results["provenance"]``: the first start as it is,
    each later one (a resume) appended to its ``"resumes"`` list without the config (which a
    resume cannot change)."""
    start = describe_start(config)
    provenance = results.get("provenance")
    if provenance is None:
        results["provenance"] = {**start, "resumes": []}
        return
    start.pop("config")
    provenance["resumes"].append(start)


def record_start_file(path: Path, config: Any, resumed: bool) -> dict[str, Any]:
    """:func:`record_start` for a job whose results are written only at its end (the bounds):
    the starts are kept in the JSON file ``path`` meanwhile. ``resumed``: this start continues
    the work the record in ``path`` began (it is appended as a resume); otherwise the record
    starts afresh. Returns the provenance to write beside the results.

    Example:
        >>> import tempfile
        >>> from iwvi.config import RunConfig
        >>> path = Path(tempfile.mkdtemp()) / "starts.json"
        >>> record_start_file(path, RunConfig(), resumed=False)["resumes"]
        []
        >>> len(record_start_file(path, RunConfig(), resumed=True)["resumes"])
        1
        >>> record_start_file(path, RunConfig(), resumed=False)["resumes"]  # a fresh start
        []
    """
    results = json.loads(path.read_text()) if resumed and path.exists() else {}
    record_start(results, config)
    path.write_text(json.dumps(results))
    return results["provenance"]
