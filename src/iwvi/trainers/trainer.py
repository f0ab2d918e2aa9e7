"""The MM loop: runs a list of phases over a run state, with hooks and a checkpoint after each."""

from __future__ import annotations

import json
import resource
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch

from iwvi.trainers.checkpoint import ensure_writable_dir, load_checkpoint, save_checkpoint
from iwvi.trainers.context import RunContext
from iwvi.trainers.machine import describe_machine
from iwvi.trainers.phases import Phase
from iwvi.trainers.provenance import record_start
from iwvi.trainers.state import RunState

__all__ = ["HOOK_POINTS", "Trainer", "phase_seed"]

HOOK_POINTS = (
    "pre_phase",
    "post_phase",
    "post_model_fit",
    "post_ratio_fit",
    "post_penalty_fit",
    "post_planning",
    "post_evaluation",
    "on_checkpoint",
    "post_train",
)
"""Where :meth:`Trainer.register_op` can attach an operation ``op(state, phase)``."""

Op = Callable[[RunState, Phase], Any]


def phase_seed(seed: int, index: int) -> int:
    """The torch seed of phase ``index`` of a run seeded ``seed`` (so a resumed run draws the
    same numbers as an uninterrupted one)."""
    return seed * 1_000_003 + 7919 * (index + 1)


class Trainer:
    """Runs (or resumes) ``phases`` over ``state``, checkpointing after each.

    The loop, for each phase not yet done::

        torch.manual_seed(phase_seed(seed, index))
        pre_phase ops;  state = phase.run(state, context);  the phase's own hook point
        post_phase ops;  checkpoint (one atomic write);  on_checkpoint ops

    then ``results.json`` and the ``post_train`` ops. Each start that has phases left records
    where the numbers come from in ``results["provenance"]`` (commit, config, command line,
    package versions, machine; :mod:`~iwvi.trainers.provenance`). Phases of outer iterations after
    ``state.last_iteration`` (set when ``joint.stop="kept"`` ends the loop) are skipped. Ops are attached with
    :meth:`register_op`, in the manner of ``torchrl.trainers.Trainer.register_op``; each
    receives the :class:`~iwvi.trainers.RunState` and the :class:`~iwvi.trainers.phases.Phase`.

    Args:
        phases: the run, e.g. :func:`iwvi.trainers.programs.joint` of the config.
        state: the run state to start from (:func:`~iwvi.trainers.make_run_state`).
        context: config, family, logger and builders (:class:`~iwvi.trainers.RunContext`).
        run_dir: where ``checkpoint.pt`` and ``results.json`` are written.

    Example:
        >>> import tempfile
        >>> from iwvi.config import BoundsConfig, EvalConfig, RunConfig
        >>> from iwvi.data import collect_offline_dataset
        >>> from iwvi.tasks import ViscousPendulum
        >>> from iwvi.trainers import make_run_state
        >>> from iwvi.trainers.phases import Bounds
        >>> cfg = RunConfig(eval=EvalConfig(num_tasks=2), bounds=BoundsConfig(random=True),
        ...                 progress=False)
        >>> family = ViscousPendulum()
        >>> data = collect_offline_dataset(family, num_tasks=25, num_transitions=10)
        >>> trainer = Trainer([Bounds("bounds", 0)], make_run_state(cfg, family, data),
        ...                   RunContext(cfg, family), tempfile.mkdtemp())
        >>> seen = []
        >>> trainer.register_op("post_phase", lambda state, phase: seen.append(phase.name))
        >>> results = trainer.train()
        >>> seen, sorted(results["bounds"])
        (['bounds'], ['random'])
    """

    def __init__(
        self,
        phases: Sequence[Phase],
        state: RunState,
        context: RunContext,
        run_dir: str | Path,
    ) -> None:
        names = [phase.name for phase in phases]
        if len(set(names)) != len(names):
            raise ValueError(f"phase names must be unique; got {names}")
        self.phases = list(phases)
        self.state, self.context = state, context
        self.run_dir = Path(run_dir)
        self.checkpoint_path = self.run_dir / "checkpoint.pt"
        self._ops: dict[str, list[Op]] = {point: [] for point in HOOK_POINTS}
        context.checkpoint = self.save  # a planning phase checkpoints while it runs
        self.machine = describe_machine()  # what this process runs on, in each phase record

    @property
    def phase_names(self) -> list[str]:
        """The names of the run's phases, in order."""
        return [phase.name for phase in self.phases]

    def register_op(self, dest: str, op: Op) -> None:
        """Attaches ``op(state, phase)`` to the hook point ``dest`` (one of :data:`HOOK_POINTS`)."""
        if dest not in self._ops:
            raise ValueError(f"hook point {dest!r} is unknown; expected one of {HOOK_POINTS}")
        self._ops[dest].append(op)

    def _call(self, dest: str, phase: Phase) -> None:
        for op in self._ops[dest]:
            op(self.state, phase)

    def train(self) -> dict[str, Any]:
        """Runs (or resumes) every phase and returns the results dict."""
        ensure_writable_dir(self.run_dir)  # fail now, not at the first checkpoint
        if self.checkpoint_path.exists():
            self.load_state_dict(load_checkpoint(self.checkpoint_path))
        state, seed = self.state, self.context.config.seed
        if state.completed < len(self.phases):  # commit, config, command, machine
            record_start(state.results, self.context.config)
        for index, phase in enumerate(self.phases):
            if index < state.completed or self.stopped_before(phase):
                continue
            torch.manual_seed(phase_seed(seed, index))
            self._call("pre_phase", phase)
            start, start_cpu = time.perf_counter(), time.thread_time()
            self.state = state = phase.run(state, self.context)
            seconds, cpu_seconds = time.perf_counter() - start, time.thread_time() - start_cpu
            state.phase_progress = None  # the phase is done
            if phase.hook != "post_phase":
                self._call(phase.hook, phase)
            record = state.phase_record(phase.name)
            # wall and thread time of this process's part (a resumed phase: since `resumed_at`)
            record["seconds"] = round(seconds, 2)
            record["cpu_seconds"] = round(cpu_seconds, 2)
            record["machine"] = self.machine
            record["peak_rss_mb"] = round(peak_rss_mb(), 1)  # of the process, so far
            self.context.log_scalar(f"{phase.name}/seconds", seconds, state.completed)
            state.completed = index + 1
            self._call("post_phase", phase)
            self.save()
            self._call("on_checkpoint", phase)
        self._summarise()
        self._call("post_train", self.phases[-1])
        return state.results

    def stopped_before(self, phase: Phase) -> bool:
        """Whether the loop ended before ``phase``: an earlier MM step kept the previous
        agent and ``joint.stop="kept"`` made its iteration the run's last."""
        last = self.state.last_iteration
        return last is not None and phase.iteration > last

    def save(self) -> None:
        """Writes :meth:`state_dict` to ``checkpoint.pt`` (one atomic write)."""
        save_checkpoint(self.state_dict(), self.checkpoint_path)

    def state_dict(self) -> dict[str, Any]:
        """The run state with the phase names it was written by."""
        return {"phase_names": self.phase_names, **self.state.state_dict()}

    def load_state_dict(self, checkpoint: dict[str, Any]) -> None:
        """Restores a :meth:`state_dict`; refuses one written by a run with other phases."""
        if checkpoint["phase_names"] != self.phase_names:
            raise ValueError(
                "the checkpoint was written by a run with other phases "
                f"({checkpoint['phase_names'][:3]}...); use another run_dir or overwrite=true"
            )
        self.state.load_state_dict(checkpoint)

    def _summarise(self) -> None:
        results = self.state.results
        iterations = results["iterations"]
        evaluated = sorted(int(k) for k, v in iterations.items() if "eval" in v)
        if 1 in evaluated:
            results["two_stage_return"] = iterations["1"]["eval"]["mean"]
        last = max(evaluated, default=0)
        planned = max((p.iteration for p in self.phases), default=0)
        if self.state.last_iteration is not None and self.state.last_iteration < planned:
            results["stopped"] = {
                "after_iteration": self.state.last_iteration,
                "planned_iterations": planned,
                "reason": "the MM step kept the previous agent (joint.stop=kept)",
            }
        if 1 in evaluated:  # each later iteration against two-stage, on the same real tasks
            first = torch.tensor(iterations["1"]["eval"]["per_task"])
            for k in evaluated[1:]:
                diff = torch.tensor(iterations[str(k)]["eval"]["per_task"]) - first
                iterations[str(k)]["paired_difference"] = {
                    "mean": float(diff.mean()),
                    "stderr": float(diff.std() / len(diff) ** 0.5),
                }
        if last > 1:
            results["joint_iteration"] = last
            results["joint_return"] = iterations[str(last)]["eval"]["mean"]
            results["paired_difference"] = iterations[str(last)].get("paired_difference")
        phases = results["phases"].values()
        results["total_seconds"] = round(sum(p.get("seconds", 0.0) for p in phases), 1)
        results["total_cpu_seconds"] = round(sum(p.get("cpu_seconds", 0.0) for p in phases), 1)
        with open(self.run_dir / "results.json", "w") as f:
            json.dump(results, f, indent=2)


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far (MB; Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
