"""The recipes' check that the command line chose a task config, so none is filled in silently.

``RunConfig.task`` defaults to the pendulum, so a command whose overrides remove the task
config group (``~task``, or ``~task +task=unknown``, where Hydra drops the addition) would
otherwise run the pendulum at its full budget. Every recipe calls :func:`check_task_choice`
first.
"""

from __future__ import annotations

from pathlib import Path

from hydra.core.hydra_config import HydraConfig

TASK_CONFIGS = Path(__file__).parent / "config" / "task"


def available_task_configs() -> list[str]:
    """The options of the ``task`` config group (``recipes/config/task/*.yaml``)."""
    return sorted(path.stem for path in TASK_CONFIGS.glob("*.yaml"))


def check_task_choice(choices: dict | None = None, overrides: list[str] | None = None) -> None:
    """Raises ``ValueError`` unless a ``task`` config was chosen.

    Args:
        choices: the config-group choices; ``None``: those of the running Hydra job (no check
            outside one, e.g. under the compose API).
        overrides: the command's overrides, for the message.

    Example:
        >>> check_task_choice({"task": "pendulum"}, [])
        >>> check_task_choice({}, ["~task", "+task=unknown"])  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: task: no task config is selected (overrides: ['~task', '+task=unknown'])...
    """
    if choices is None:
        if not HydraConfig.initialized():
            return
        hydra_cfg = HydraConfig.get()
        choices, overrides = dict(hydra_cfg.runtime.choices), list(hydra_cfg.overrides.task)
    if choices.get("task") is not None:
        return
    raise ValueError(
        f"task: no task config is selected (overrides: {overrides}); expected task=NAME with "
        f"NAME one of {available_task_configs()} (recipes/config/task/), e.g. task=pendulum, "
        "or task=custom family=my_module:MyFamily for your own family"
    )
