"""Builders shared by the recipes: config → data, logger, trainer with its hooks."""

from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import sys
from dataclasses import is_dataclass
from pathlib import Path

import torch
from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from iwvi.config import RunConfig
from iwvi.config_checks import check_run_config
from iwvi.data import collect_offline_dataset, load_dataset, save_dataset
from iwvi.evaluation import spearman
from iwvi.evaluation.figures import (
    plot_encoding_vs_params,
    plot_fit_curves,
    plot_offline_log_ratio,
    plot_trajectories,
)
from iwvi.tasks import make_family
from iwvi.trainers.checkpoint import ensure_writable_dir
from iwvi.trainers.joint import JointTrainer
from iwvi.utils import make_logger
from iwvi.utils.runlock import RunLock

ConfigStore.instance().store(name="run_schema", node=RunConfig)
log = logging.getLogger(__name__)


def to_run_config(cfg: DictConfig) -> RunConfig:
    """The typed config, checked by the dataclasses before any work starts.

    A bad value fails here, before the run directory, the logger or the data exist, with
    the config section named: ``ValueError: vae_fit: FitConfig: patience=0; expected > 0``.
    """
    try:
        return OmegaConf.to_object(cfg)
    except ValueError as err:
        section = _failing_section(cfg)
        if isinstance(err, OmegaConfBaseException) or section is None:
            raise  # OmegaConf's own errors carry full_key; top-level ones need no prefix
        raise ValueError(f"{section}: {err}") from None


def _failing_section(cfg: DictConfig, prefix: str = "") -> str | None:
    """The deepest config section whose dataclass check fails (``penalty.fit``), if any."""
    for key in cfg:
        node = cfg._get_node(key)
        if not OmegaConf.is_dict(node) or not is_dataclass(OmegaConf.get_type(node)):
            continue
        try:
            OmegaConf.to_object(node)
        except ValueError:
            return _failing_section(node, f"{prefix}{key}.") or f"{prefix}{key}"
    return None


_RUNTIME_ONLY = ("progress", "overwrite", "logger", "run_dir")
"""Settings that may change between resumes (``run_dir``: the same place, spelled another way)."""


FORMER_BEHAVIOUR = {
    "model.angle_features": False,
    **{
        f"{fit}.score_initial": False
        for fit in ("vae_fit", "penalty.fit", "ratio.fit", "belief.prior_fit")
    },
}
"""Fields added with a default that changed what a run does, and the value that gives the
behaviour of runs saved before they existed (commit b9dc89a). Other added fields default to
the earlier behaviour."""


def config_conflicts(
    saved: dict, current: dict, prefix: str = "", former: dict | None = None
) -> list[str]:
    """``key: saved → current`` for every setting of ``current`` that differs from ``saved``.

    A key that ``saved`` lacks is a field added to the config since that run was made. It is a
    conflict only if it is in ``former`` (default :data:`FORMER_BEHAVIOUR`) and its current
    value differs from the one that reproduces the earlier behaviour.

    Example:
        >>> config_conflicts({"a": 1, "b": {"c": 2}}, {"a": 1, "b": {"c": 3}, "new": 0})
        ['b.c: 2 → 3']
        >>> config_conflicts({"a": 1}, {"a": 1, "new": True}, former={"new": False})
        ['new: (before it existed: False) → True']
    """
    former = FORMER_BEHAVIOUR if former is None else former
    conflicts = []
    for key, old in saved.items():
        name = f"{prefix}{key}"
        if key not in current:
            conflicts.append(f"{name}: {old!r} → (removed)")
        elif isinstance(old, dict) and isinstance(current[key], dict):
            conflicts += config_conflicts(old, current[key], f"{name}.", former)
        elif old != current[key]:
            conflicts.append(f"{name}: {old!r} → {current[key]!r}")
    for key in current.keys() - saved.keys():
        name = f"{prefix}{key}"
        for field, value in former.items():
            if field == name or field.startswith(f"{name}."):
                now = (
                    _lookup(current[key], field[len(name) + 1 :]) if field != name else current[key]
                )
                if now != value:
                    conflicts.append(f"{field}: (before it existed: {value!r}) → {now!r}")
    return conflicts


def _lookup(tree, dotted: str):
    for part in dotted.split("."):
        tree = tree[part]
    return tree


def prepare_run_dir(config: RunConfig, cfg: DictConfig) -> Path:
    """Creates the run directory; refuses one that holds another config's run."""
    run_dir = ensure_writable_dir(config.run_dir)
    saved = run_dir / "run_config.yaml"
    identity = OmegaConf.to_container(cfg, resolve=True)
    for runtime_only in _RUNTIME_ONLY:
        identity.pop(runtime_only, None)
    conflicts = []
    if saved.exists():
        earlier = OmegaConf.to_container(OmegaConf.load(saved), resolve=True)
        for runtime_only in _RUNTIME_ONLY:
            earlier.pop(runtime_only, None)
        conflicts = config_conflicts(earlier, identity)
    if conflicts and not config.overwrite:
        raise FileExistsError(
            f"run_dir {str(run_dir)!r} holds a run with another config ({saved}: "
            f"{'; '.join(conflicts[:3])}); choose another run_dir, or pass overwrite=true "
            "to replace it"
        )
    if conflicts:  # overwrite=true: start afresh
        for name in ("checkpoint.pt", "checkpoint.pt.sha256", "results.json"):
            (run_dir / name).unlink(missing_ok=True)
        if config.data.path is None:  # the earlier run's dataset may not be this config's
            shutil.rmtree(run_dir / "offline_data", ignore_errors=True)
    saved.write_text(OmegaConf.to_yaml(OmegaConf.create(identity)))
    return run_dir


def make_run_logger(config: RunConfig, run_dir: Path, cfg: DictConfig):
    """The run's torchrl logger (``None`` for ``logger.backend=none``), its hparams logged."""
    logger = make_logger(
        config.logger.backend,
        run_dir,
        f"{config.name}_{config.task}_seed{config.seed}",
        project=config.logger.project,
        mode=config.logger.mode,
    )
    if logger is not None:
        logger.log_hparams(OmegaConf.to_container(cfg, resolve=True))
    return logger


def make_data(config: RunConfig, run_dir: Path):
    """The offline dataset: loaded from data.path, from the run directory, or collected."""
    family = make_family(config.task, variant=config.variant)
    if config.data.path:
        data, _ = load_dataset(config.data.path, family)
        return family, data
    path = run_dir / "offline_data"
    if path.exists():
        data, _ = load_dataset(path, family)
        return family, data
    data = collect_offline_dataset(
        family,
        num_tasks=config.data.num_tasks,
        num_transitions=config.data.num_transitions,
        seed=config.seed,
        device=config.device,
    )
    save_dataset(
        data, path, info={"task": config.task, "variant": config.variant, "seed": config.seed}
    )
    return family, data


def register_figure_hooks(trainer: JointTrainer, run_dir: Path, logger) -> None:
    """PNG figures after each fit, ratio fit and evaluation, and the learning curves at the end."""
    figures = run_dir / "figures"

    def log_image(name: str, path: Path) -> None:
        if logger is not None:
            logger.log_image(name, path, step=trainer.completed)

    def encoding(tr: JointTrainer, phase) -> None:
        params = tr.data["task_params"][:, 0]  # ground truth, for analysis only
        correlations = {
            f"z{i}_vs_{name}": spearman(tr.task_loc[:, i], params[:, j])
            for i in range(tr.task_loc.shape[-1])
            for j, name in enumerate(tr.family.param_names)
        }
        tr.results.setdefault("encoder_spearman", {})[phase.name] = correlations
        for name, value in correlations.items():
            if logger is not None:
                logger.log_scalar(f"{phase.name}/spearman_{name}", value, step=tr.completed)
        tag = phase.name.replace("/", "_")
        path = plot_encoding_vs_params(
            tr.task_loc,
            params,
            tr.family.param_names,
            figures / f"{tag}_mu_vs_params.png",
            title=f"{phase.name}: encoder mean vs true parameters",
            num_validation=tr.config.data.num_validation,
        )
        log_image("figures/mu_vs_params", path)

    def log_ratio(tr: JointTrainer, phase) -> None:
        tag = phase.name.replace("/", "_")
        path = plot_offline_log_ratio(
            tr.data["observation"],
            tr.ratio_weight.log(),
            figures / f"{tag}_log_w.png",
            title=f"{phase.name}: log ŵ on the offline data",
        )
        log_image("figures/log_w", path)

    def trajectories(tr: JointTrainer, phase) -> None:
        states = tr.last_evaluation.rollout["observation"]
        tag = phase.name.replace("/", "_")
        path = plot_trajectories(
            states,
            tr.family.state_names,
            figures / f"{tag}_trajectories.png",
            title=f"{phase.name}: real trajectories (return {tr.last_evaluation.mean:.2f})",
        )
        log_image("figures/trajectories", path)

    def curves(tr: JointTrainer, phase) -> None:
        path = plot_fit_curves(tr.results.get("curves", {}), figures / "learning_curves.png")
        log_image("figures/learning_curves", path)

    trainer.register_op("post_model_fit", encoding)
    trainer.register_op("post_ratio_fit", log_ratio)
    trainer.register_op("post_evaluation", trajectories)
    trainer.register_op("post_train", curves)


def register_progress_hooks(trainer: JointTrainer) -> None:
    """One line per finished phase on stdout."""

    def report(tr: JointTrainer, phase) -> None:
        seconds = tr.results["phases"].get(phase.name, {}).get("seconds", float("nan"))
        extra = ""
        if phase.name.endswith("evaluation"):
            extra = f"  return {tr.last_evaluation.mean:.2f} ± {tr.last_evaluation.stderr:.2f}"
        print(
            f"[{tr.completed}/{len(tr.phases)}] {phase.name} done in {seconds:.1f}s{extra}",
            file=sys.stderr,
            flush=True,
        )

    trainer.register_op("on_checkpoint", report)


KILL_AT_ENV = "IWVI_KILL_AT"
"""Fault-injection test facility: ``IWVI_KILL_AT="<hook point>:<phase name>"`` (e.g.
``post_ratio_fit:it2/iw0/ratio``) makes the job SIGKILL itself when that hook point of that
phase fires, inside the phase and before its checkpoint, so tests can check that rerunning the
same command resumes after a ``kill -9`` in any phase. Unset (always, outside tests): no op."""


def register_kill_switch(trainer: JointTrainer) -> None:
    """Attaches the :data:`KILL_AT_ENV` fault injection when the variable is set."""
    target = os.environ.get(KILL_AT_ENV)
    if not target:
        return
    point, _, phase_name = target.partition(":")
    if phase_name not in {p.name for p in trainer.phases}:
        raise ValueError(f"{KILL_AT_ENV}={target!r}: the run has no phase {phase_name!r}")

    def kill(tr: JointTrainer, phase) -> None:
        if phase.name == phase_name:
            os.kill(os.getpid(), signal.SIGKILL)

    trainer.register_op(point, kill)


def run(cfg: DictConfig) -> dict:
    """The whole job of recipes/joint_opt.py and recipes/two_stage.py."""
    torch.set_num_threads(1)
    # in Hydra's job log: what a launcher's worker process runs with (docs/performance.md)
    log.info(
        "threads: torch %d, OMP_NUM_THREADS=%s, pid %d",
        torch.get_num_threads(),
        os.environ.get("OMP_NUM_THREADS"),
        os.getpid(),
    )
    config = to_run_config(cfg)
    check_run_config(cfg, config)  # unknown keys, device, budgets, data sizes: before any write
    with RunLock(ensure_writable_dir(config.run_dir)):  # one run per run directory
        run_dir = prepare_run_dir(config, cfg)
        logger = make_run_logger(config, run_dir, cfg)
        torch.manual_seed(config.seed)
        family, data = make_data(config, run_dir)
        trainer = JointTrainer(config, family, data, run_dir, logger)
        register_progress_hooks(trainer)
        register_figure_hooks(trainer, run_dir, logger)
        register_kill_switch(trainer)
        results = trainer.train()
    summary = {
        k: results[k]
        for k in ("two_stage_return", "joint_return", "paired_difference", "total_seconds")
        if k in results
    }
    summary["bounds"] = {k: v["mean"] for k, v in results.get("bounds", {}).items()}
    print(json.dumps(summary, indent=2))
    print(f"results: {run_dir / 'results.json'}")
    return results
