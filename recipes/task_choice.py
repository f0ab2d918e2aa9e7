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


def task_family_alias(argv: list[str]) -> list[str]:
    """``argv`` with ``task.family=X`` and ``task.variant=X`` spelled as ``family=X`` and
    ``variant=X`` (``task`` is the task config's name, a string, so Hydra cannot set a field
    inside it); any other ``task.<key>=`` is an error naming what was given and what to
    write instead.

    Example:
        >>> task_family_alias(["joint_opt.py", "task=custom", "task.family=mod:Cls"])
        ['joint_opt.py', 'task=custom', 'family=mod:Cls']
        >>> task_family_alias(["joint_opt.py", "task=cartpole", "task.variant=authors"])
        ['joint_opt.py', 'task=cartpole', 'variant=authors']
        >>> task_family_alias(["joint_opt.py", "task.z_dim=2"])  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: task.z_dim=2: task is the task config's name ...
    """
    out = []
    for arg in argv:
        key, sep, value = arg.partition("=")
        bare = key.lstrip("+~")
        if sep and bare in ("task.family", "task.variant"):
            out.append(f"{bare.removeprefix('task.')}={value}")
        elif sep and bare.startswith("task."):
            raise ValueError(
                f"{arg}: task is the task config's name (one of {available_task_configs()}), "
                "not a section; set model sizes under model.*, and your own family with "
                "task=custom family=module:Class (or task.family=module:Class)"
            )
        else:
            out.append(arg)
    return out
