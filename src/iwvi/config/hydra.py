"""The Hydra schema of the recipes and the typed config from Hydra's.

Importing this module registers the structured configs ``run_schema`` (:class:`RunConfig`),
``policy_evaluation_schema`` (:class:`PolicyEvaluationRunConfig`) and ``peer_schema``
(:class:`~iwvi.config.peer.PeerRunConfig`) that the recipes' YAML files start from.

Example:
    >>> from omegaconf import OmegaConf
    >>> cfg = OmegaConf.structured(RunConfig)
    >>> to_run_config(cfg).task
    'pendulum'
    >>> cfg.vae_fit.patience = 0
    >>> to_run_config(cfg)
    Traceback (most recent call last):
    ...
    ValueError: vae_fit: FitConfig: patience=0; expected > 0
"""

from __future__ import annotations

from dataclasses import is_dataclass
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from iwvi.config.peer import PeerRunConfig
from iwvi.config.run import PolicyEvaluationRunConfig, RunConfig

__all__ = ["failing_section", "settings", "to_run_config"]

ConfigStore.instance().store(name="run_schema", node=RunConfig)
ConfigStore.instance().store(name="policy_evaluation_schema", node=PolicyEvaluationRunConfig)
ConfigStore.instance().store(name="peer_schema", node=PeerRunConfig)


def to_run_config(cfg: DictConfig) -> RunConfig:
    """The typed config, checked by the dataclasses before any work starts.

    A bad value fails here, before the run directory, the logger or the data exist, with
    the config section named: ``ValueError: vae_fit: FitConfig: patience=0; expected > 0``.
    """
    try:
        return OmegaConf.to_object(cfg)
    except ValueError as err:
        section = failing_section(cfg)
        if isinstance(err, OmegaConfBaseException) or section is None:
            raise  # OmegaConf's own errors carry full_key; top-level ones need no prefix
        raise ValueError(f"{section}: {err}") from None


def failing_section(cfg: DictConfig, prefix: str = "") -> str | None:
    """The deepest config section whose dataclass check fails (``penalty.fit``), if any."""
    for key in cfg:
        node = cfg[key]
        if not isinstance(node, DictConfig) or not is_dataclass(OmegaConf.get_type(node)):
            continue
        try:
            OmegaConf.to_object(node)
        except ValueError:
            return failing_section(node, f"{prefix}{key}.") or f"{prefix}{key}"
    return None


def settings(cfg: DictConfig) -> dict[str, Any]:
    """The run's config as a plain, resolved dict (what ``run_config.yaml`` records)."""
    return OmegaConf.to_container(cfg, resolve=True)
