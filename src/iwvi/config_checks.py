"""Checks of a whole run's config that the dataclasses alone cannot make, before any work.

:func:`check_run_config` refuses keys the schema does not know (a Hydra ``+key=value`` or
``++key=value`` addition would otherwise be carried along and ignored), a device that is not
a torch device or not present, a SAC warm-up that leaves no update, and ``data.num_tasks``
or ``data.num_transitions`` that disagree with the dataset at ``data.path`` (whose sizes are
the ones used). Each error names the field; all are raised before the run directory exists.
"""

from __future__ import annotations

import dataclasses
import difflib
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from iwvi.config import RunConfig
from iwvi.data.storage import dataset_batch_size
from iwvi.models.belief import belief_factory

__all__ = [
    "check_budgets",
    "check_dataset_sizes",
    "check_device",
    "check_known_keys",
    "check_run_config",
]


COLLECTION_SETTINGS = {"action_scale": 1.0, "initial_low": None, "initial_high": None}
"""The ``data`` fields that shape collected data, with their unset values (a saved dataset
at ``data.path`` is loaded as it is, so none may be set with it)."""


def check_run_config(cfg: DictConfig, config: RunConfig) -> None:
    """All the checks below, for the Hydra config ``cfg`` and its typed form ``config``.

    Example:
        >>> cfg = OmegaConf.structured(RunConfig)
        >>> check_run_config(cfg, OmegaConf.to_object(cfg))  # the defaults pass
    """
    check_known_keys(cfg)
    check_device(config.device)
    check_budgets(config)
    belief_factory(config.belief.kind)  # the kind is registered (ValueError naming the kinds)
    if config.data.path is not None:
        check_dataset_sizes(config, dataset_batch_size(config.data.path))
        for name, unset in COLLECTION_SETTINGS.items():
            value = getattr(config.data, name)
            if value != unset:
                raise ValueError(
                    f"data.{name}={value} shapes collected data, but data.path="
                    f"{config.data.path!r} loads a saved dataset; leave data.{name}={unset}"
                )


def check_known_keys(cfg: DictConfig) -> None:
    """Raises ``ValueError`` for a key of ``cfg`` that its structured schema lacks, naming the
    key and the nearest valid one.

    Example:
        >>> cfg = OmegaConf.structured(RunConfig)
        >>> OmegaConf.update(cfg, "vae_fit.lrr", 0.1, force_add=True)  # as +vae_fit.lrr=0.1
        >>> check_known_keys(cfg)
        Traceback (most recent call last):
        ...
        ValueError: unknown config key 'vae_fit.lrr' (a +key/++key addition that nothing reads); did you mean 'vae_fit.lr'?
    """
    valid = list(_valid_keys(OmegaConf.get_type(cfg)))
    for key in _keys(cfg):
        if key not in valid:
            section = key.rpartition(".")[0]
            siblings = [k for k in valid if k.rpartition(".")[0] == section]
            nearest = difflib.get_close_matches(key, siblings, n=1, cutoff=0.6)
            nearest = nearest or difflib.get_close_matches(key, valid, n=1, cutoff=0.0)
            raise ValueError(
                f"unknown config key {key!r} (a +key/++key addition that nothing reads); "
                f"did you mean {nearest[0]!r}?"
            )


def _keys(cfg: DictConfig, prefix: str = ""):
    """Every dotted key of ``cfg`` down to its schema sections' fields, values unresolved."""
    for key, value in cfg.items_ex(resolve=False):
        name = f"{prefix}{key}"
        yield name
        if isinstance(value, DictConfig) and dataclasses.is_dataclass(OmegaConf.get_type(value)):
            yield from _keys(value, f"{name}.")


def _valid_keys(schema, prefix: str = ""):
    """Every dotted key the dataclass ``schema`` defines, nested sections included."""
    if not dataclasses.is_dataclass(schema):
        return
    defaults = schema()
    for field in dataclasses.fields(schema):
        name = f"{prefix}{field.name}"
        yield name
        value = getattr(defaults, field.name)
        if dataclasses.is_dataclass(value):
            yield from _valid_keys(type(value), f"{name}.")


def check_device(device: str) -> torch.device:
    """The parsed ``device``, or a ``ValueError`` naming it if torch cannot use it here.

    Example:
        >>> check_device("cpu")
        device(type='cpu')
        >>> check_device("banana")
        Traceback (most recent call last):
        ...
        ValueError: device='banana' is not a torch device (...); expected 'cpu', 'cuda', 'cuda:<index>' or 'mps'
    """
    expected = "expected 'cpu', 'cuda', 'cuda:<index>' or 'mps'"
    try:
        parsed = torch.device(device)
    except (RuntimeError, ValueError, TypeError) as err:
        raise ValueError(f"device={device!r} is not a torch device ({err}); {expected}") from None
    if parsed.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0 or (parsed.index or 0) >= count:
            raise ValueError(
                f"device={device!r} is not available: this machine has {count} CUDA device(s); "
                "use device=cpu or an index below the count"
            )
    elif parsed.type == "mps":
        if not torch.backends.mps.is_available():
            raise ValueError(f"device={device!r} is not available on this machine; use device=cpu")
    elif parsed.type != "cpu":
        raise ValueError(f"device={device!r} has type {parsed.type!r}; {expected}")
    return parsed


def check_budgets(config: RunConfig) -> None:
    """Raises ``ValueError`` when SAC's random warm-up covers a whole planning budget (the
    planner would never update).

    Example:
        >>> from iwvi.config.sac import SACConfig
        >>> check_budgets(RunConfig(sac=SACConfig(warmup_transitions=500, total_transitions=500)))
        Traceback (most recent call last):
        ...
        ValueError: sac: warmup_transitions=500 >= total_transitions=500: every step would be a random warm-up step and the planner would never update; expected warmup_transitions < total_transitions
    """
    sac = config.sac
    budgets = [("total_transitions", sac.total_transitions)]
    if config.bounds.oracle:
        budgets.append(("bounds.oracle_transitions", config.bounds.oracle_transitions))
    for name, total in budgets:
        if sac.warmup_transitions >= total:
            raise ValueError(
                f"sac: warmup_transitions={sac.warmup_transitions} >= {name}={total}: every "
                "step would be a random warm-up step and the planner would never update; "
                f"expected warmup_transitions < {name}"
            )


def check_dataset_sizes(config: RunConfig, batch_size: tuple[int, ...]) -> None:
    """Raises ``ValueError`` when ``data.num_tasks``/``data.num_transitions`` differ from the
    ``[M, N]`` batch size of the dataset at ``data.path``: the config must state the sizes
    that are used, since the run directory keeps it as the run's identity.

    Example:
        >>> from iwvi.config import DataConfig
        >>> config = RunConfig(data=DataConfig(path="ds", num_tasks=100, num_transitions=200))
        >>> check_dataset_sizes(config, (50, 200))
        Traceback (most recent call last):
        ...
        ValueError: data.num_tasks=100 but the dataset at data.path='ds' has 50 tasks; set data.num_tasks=50
    """
    if len(batch_size) != 2:
        return  # not [M, N]: load_dataset's validation names the fault
    data = config.data
    for name, value, size, what in (
        ("num_tasks", data.num_tasks, batch_size[0], "tasks"),
        ("num_transitions", data.num_transitions, batch_size[1], "transitions per task"),
    ):
        if value != size:
            raise ValueError(
                f"data.{name}={value} but the dataset at data.path={str(Path(data.path))!r} "
                f"has {size} {what}; set data.{name}={size}"
            )
