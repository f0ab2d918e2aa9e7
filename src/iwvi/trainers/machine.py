"""What a run ran on: the CPU model, its vector extensions, whether it multiplies bf16
natively, torch's threads.

Speeds differ by CPU several-fold (bf16 planning only pays where the CPU multiplies bf16
natively), so every phase record names the machine that ran it, and results compare runs
only where the machine is the same.

Example:
    >>> machine = describe_machine()
    >>> sorted(machine)
    ['cpu', 'cpu_cores', 'cpu_extensions', 'native_bf16', 'torch', 'torch_threads']
    >>> isinstance(machine["cpu"], str) and machine["torch_threads"] >= 1
    True
"""

from __future__ import annotations

import os
import platform
from pathlib import Path
from typing import Any

import torch

from iwvi.planning import native_bf16

CPUINFO = Path("/proc/cpuinfo")


def cpu_model(cpuinfo: Path = CPUINFO) -> str:
    """The CPU's model name (Linux ``/proc/cpuinfo``; elsewhere ``platform.processor()``),
    or ``"unknown"``.

    Example:
        >>> cpu_model(Path("/no/such/file")) == (platform.processor() or "unknown")
        True
    """
    try:
        lines = cpuinfo.read_text().splitlines()
    except OSError:
        return platform.processor() or "unknown"
    for line in lines:
        key, _, value = line.partition(":")
        if key.strip() == "model name" and value.strip():
            return value.strip()
    return platform.processor() or "unknown"


EXTENSIONS = ("avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile")
"""The x86 extensions that decide the planner's speed (``/proc/cpuinfo`` flag names)."""


def cpu_extensions(cpuinfo: Path = CPUINFO) -> list[str]:
    """Which of :data:`EXTENSIONS` the CPU has (empty where ``cpuinfo`` cannot be read).

    Example:
        >>> cpu_extensions(Path("/no/such/file"))
        []
    """
    try:
        lines = cpuinfo.read_text().splitlines()
    except OSError:
        return []
    flags = next((line.partition(":")[2].split() for line in lines if line.startswith("flags")), [])
    return [name for name in EXTENSIONS if name in flags]


def describe_machine() -> dict[str, Any]:
    """The CPU model, its cores and :data:`EXTENSIONS`, native bf16 (AMX or AVX512-BF16),
    torch version and its thread count."""
    return {
        "cpu": cpu_model(),
        "cpu_cores": os.cpu_count(),
        "cpu_extensions": cpu_extensions(),
        "native_bf16": native_bf16("cpu"),
        "torch": str(torch.__version__),
        "torch_threads": torch.get_num_threads(),
    }
