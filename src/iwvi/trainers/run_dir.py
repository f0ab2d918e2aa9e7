"""The run directory: the config it was made with (and how older runs' configs compare), and
its offline dataset.

A run directory holds ``run_config.yaml`` (the settings that define the run),
``checkpoint.pt``, ``results.json``, ``figures/`` and, unless ``data.path`` is given,
``offline_data/``. :func:`prepare_run_dir` refuses a directory that holds a run of another
config; :data:`FORMER_BEHAVIOUR` says which config fields added since need a value to
reproduce runs saved before they existed.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf
from tensordict import TensorDict

from iwvi.config import RunConfig, task_family
from iwvi.data import collect_offline_dataset, load_dataset, save_dataset
from iwvi.tasks import TaskFamily, UniformBox
from iwvi.trainers.checkpoint import ensure_writable_dir

__all__ = [
    "FORMER_BEHAVIOUR",
    "RUNTIME_ONLY",
    "collect_run_dataset",
    "config_conflicts",
    "make_offline_data",
    "prepare_run_dir",
]


RUNTIME_ONLY = (
    *("progress", "overwrite", "logger", "run_dir", "hooks", "checkpoint_every", "threads"),
)
"""Settings that may change between resumes (``run_dir``: the same place, spelled another way)."""


FORMER_BEHAVIOUR = {
    "model.angle_features": False,
    **{
        f"{fit}.score_initial": False
        for fit in ("vae_fit", "penalty.fit", "ratio.fit", "belief.prior_fit")
    },
    "sac.angle_features": False,
    "sac.check_every": 0,
    "objective.accept_if_not_worse": False,
    "bounds.oracle_best_iterate": False,
    "objective.mm_test": "policy",
    "penalty.model_loss_weighting": "joint",
}
"""Fields added with a default that changed what a run does, and the value that gives the
behaviour of runs saved before they existed (the first four: commit b9dc89a; the next three:
the monotone MM loop; then the oracle's best iterate; then the MM test over the whole iteration;
the last: eq. 6's per-task weighting of ℓ̃). Other added fields default to the earlier
behaviour."""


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


def prepare_run_dir(config: RunConfig, settings: dict[str, Any]) -> Path:
    """Creates the run directory; refuses one that holds another config's run.

    ``settings`` is the run's config as a plain, resolved dict (``OmegaConf.to_container``);
    all but :data:`RUNTIME_ONLY` are written to ``run_config.yaml`` and compared with the
    ones saved there by an earlier run of the directory.
    """
    run_dir = ensure_writable_dir(config.run_dir)
    saved = run_dir / "run_config.yaml"
    identity = dict(settings)
    for runtime_only in RUNTIME_ONLY:
        identity.pop(runtime_only, None)
    conflicts = []
    if saved.exists():
        earlier = OmegaConf.to_container(OmegaConf.load(saved), resolve=True)
        for runtime_only in RUNTIME_ONLY:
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


def collect_run_dataset(config: RunConfig, family: TaskFamily) -> TensorDict:
    """Collects (without saving) the offline dataset that ``config.data`` describes, seeded
    by ``config.seed``: its sizes, the behaviour's action range and where episodes start.

    Example:
        >>> from iwvi.config import DataConfig
        >>> box = DataConfig(num_tasks=4, num_transitions=3, num_validation=1)
        >>> box.initial_low, box.initial_high = [3.0, 0.0], [3.0, 0.0]
        >>> config = RunConfig(data=box)
        >>> collect_run_dataset(config, task_family(config))["observation"][:, 0].tolist()
        [[3.0, 0.0], [3.0, 0.0], [3.0, 0.0], [3.0, 0.0]]
    """
    settings = config.data
    initial_law = None
    if settings.initial_low is not None:
        initial_law = UniformBox(settings.initial_low, settings.initial_high, family.state_names)
    return collect_offline_dataset(
        family,
        num_tasks=settings.num_tasks,
        num_transitions=settings.num_transitions,
        seed=config.seed,
        device=config.device,
        action_scale=settings.action_scale,
        initial_law=initial_law,
    )


def make_offline_data(config: RunConfig, run_dir: Path) -> tuple[TaskFamily, TensorDict]:
    """The offline dataset: loaded from data.path, from the run directory, or collected."""
    family = task_family(config)
    if config.data.path:
        data, _ = load_dataset(config.data.path, family)
        return family, data
    path = run_dir / "offline_data"
    if path.exists():
        data, _ = load_dataset(path, family)
        return family, data
    data = collect_run_dataset(config, family)
    info = {"task": config.task, "variant": config.variant, "seed": config.seed}
    info["action_scale"] = config.data.action_scale
    if config.data.initial_low is not None:
        info["initial_box"] = [list(config.data.initial_low), list(config.data.initial_high)]
    save_dataset(data, path, info=info)
    return family, data
