"""Test-only fault injection, attached to a recipe run as a hook by import path:

    PYTHONPATH=tests IWVI_KILL_AT=post_ratio_fit:it2/iw0/ratio \\
        python recipes/joint_opt.py hooks=[fault_injection:register_kill_switch] ...

makes the job SIGKILL itself when that hook point of that phase fires, inside the phase and
before its checkpoint, so tests can check that rerunning the same command resumes after a
``kill -9`` in any phase.
"""

from __future__ import annotations

import os
import signal

from iwvi.trainers import Trainer

KILL_AT_ENV = "IWVI_KILL_AT"
"""``"<hook point>:<phase name>"``, e.g. ``post_ratio_fit:it2/iw0/ratio``."""


def register_kill_switch(trainer: Trainer) -> None:
    """Attaches the :data:`KILL_AT_ENV` fault injection when the variable is set."""
    target = os.environ.get(KILL_AT_ENV)
    if not target:
        return
    point, _, phase_name = target.partition(":")
    if phase_name not in trainer.phase_names:
        raise ValueError(f"{KILL_AT_ENV}={target!r}: the run has no phase {phase_name!r}")

    def kill(state, phase) -> None:
        if phase.name == phase_name:
            os.kill(os.getpid(), signal.SIGKILL)

    trainer.register_op(point, kill)
