"""Checkpoints (issue 17): data only (weights_only), one atomic file, kill -9 at any instant."""

from __future__ import annotations

import hashlib
import io
import os
import pickle
import random
import re
import signal
import threading
import time

import numpy as np
import pytest
import torch

from conftest import Payload, assert_same_results, make_trainer, tiny_config
from iwvi.trainers import checkpoint as checkpoint_module
from iwvi.trainers import trainer as trainer_module
from iwvi.trainers.checkpoint import CheckpointError, load_checkpoint, save_checkpoint


def planted_bytes(marker) -> bytes:
    buffer = io.BytesIO()
    torch.save({"completed": 0, "model": Payload(marker)}, buffer)
    return buffer.getvalue()


def test_the_payload_is_live(tmp_path):
    """The control: unpickled without restrictions, the planted bytes do create the marker."""
    marker = tmp_path / "marker"
    pickle.loads(pickle.dumps(Payload(marker))).close()
    assert marker.exists()


@pytest.mark.parametrize("layout", ["earlier two-file format", "digest header"])
def test_a_planted_checkpoint_is_refused_and_runs_nothing(layout, tmp_path):
    marker = tmp_path / "marker"
    payload = planted_bytes(marker)
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    ckpt = run_dir / "checkpoint.pt"
    digest = hashlib.sha256(payload).hexdigest()
    if layout == "digest header":  # a valid digest: whoever planted it could compute it
        ckpt.write_bytes(b"iwvi-checkpoint/1 sha256=" + digest.encode() + b"\n" + payload)
    else:
        ckpt.write_bytes(payload)
        (run_dir / "checkpoint.pt.sha256").write_text(digest)
    trainer = make_trainer(tiny_config(outer=1), run_dir)
    ran = []
    trainer.register_op("pre_phase", lambda state, p: ran.append(p.name))
    with pytest.raises(CheckpointError, match="was refused: it holds something other than"):
        trainer.train()
    assert not marker.exists() and ran == []


def test_the_trainer_state_is_data_only_and_round_trips(tmp_path):
    trainer = make_trainer(tiny_config(outer=1), tmp_path)
    trainer.train()
    state = load_checkpoint(tmp_path / "checkpoint.pt")  # weights_only=True
    assert state["completed"] == len(trainer.phases)
    saved, live = state["policy_state"]["policy"], trainer.state.policy_state["policy"]
    assert saved.keys() == live.keys() and all(torch.equal(v, live[k]) for k, v in saved.items())
    assert state["results"]["iterations"] == trainer.state.results["iterations"]


def test_a_value_weights_only_would_refuse_is_refused_at_save_naming_its_key(tmp_path):
    path = tmp_path / "ckpt.pt"
    save_checkpoint({"step": 1}, path)
    with pytest.raises(TypeError, match=re.escape("'results/iterations/1/kappa' is a numpy")):
        save_checkpoint({"results": {"iterations": {"1": {"kappa": np.float64(2.0)}}}}, path)
    assert load_checkpoint(path) == {"step": 1}  # nothing was written


def test_an_earlier_format_checkpoint_is_read_then_replaced(tmp_path):
    path = tmp_path / "checkpoint.pt"
    buffer = io.BytesIO()
    torch.save({"step": 4}, buffer)
    path.write_bytes(buffer.getvalue())
    sidecar = tmp_path / "checkpoint.pt.sha256"
    sidecar.write_text(hashlib.sha256(buffer.getvalue()).hexdigest())
    assert load_checkpoint(path) == {"step": 4}
    sidecar.write_text("0" * 64)
    with pytest.raises(CheckpointError, match="corrupted or truncated"):
        load_checkpoint(path)
    save_checkpoint({"step": 5}, path)
    assert not sidecar.exists() and load_checkpoint(path) == {"step": 5}
    path.write_bytes(buffer.getvalue())  # neither header nor checksum file
    with pytest.raises(CheckpointError, match="is not an iwvi checkpoint"):
        load_checkpoint(path)


def _fork(child) -> int:
    pid = os.fork()
    if pid == 0:  # the child never returns into pytest
        try:
            child()
        finally:
            os._exit(0)
    return pid


class _HalfWritten:
    """A file whose ``write`` writes the first ``keep`` bytes, then kills the process."""

    def __init__(self, file, keep: int) -> None:
        self.file, self.keep = file, keep

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.file.close()

    def write(self, data: bytes) -> int:
        self.file.write(data[: self.keep])
        self.file.flush()
        os.kill(os.getpid(), signal.SIGKILL)

    def __getattr__(self, name):
        return getattr(self.file, name)


def _killed_while_saving(path, stage: str, keep: int = 0) -> None:
    """In a child process: ``save_checkpoint({"step": 1})`` over ``path``, SIGKILLed at
    ``stage`` of the atomic write (inside the data write after ``keep`` bytes, at the file's
    fsync, just before the rename, or just after it)."""
    module = checkpoint_module

    def kill(*args):
        os.kill(os.getpid(), signal.SIGKILL)

    def child():
        if stage == "write":
            real_open = open
            module.open = lambda *a, **k: _HalfWritten(real_open(*a, **k), keep)
        elif stage == "fsync":
            module.os.fsync = kill
        elif stage == "before_rename":
            module.os.replace = kill
        elif stage == "after_rename":
            real_replace = os.replace

            def replace_then_kill(*args):
                real_replace(*args)
                kill()

            module.os.replace = replace_then_kill
        save_checkpoint({"step": 1, "w": torch.ones(500_000)}, path)

    pid = _fork(child)
    _, status = os.waitpid(pid, 0)
    assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL, stage


@pytest.mark.parametrize(
    ("stage", "keep", "expected"),
    [
        *(("write", keep, 0) for keep in (0, 7, 100, 1_000_000)),
        ("fsync", 0, 0),
        ("before_rename", 0, 0),
        ("after_rename", 0, 1),
    ],
)
def test_kill_9_inside_each_stage_of_a_write_leaves_the_previous_or_the_new(
    stage, keep, expected, tmp_path
):
    path = tmp_path / "checkpoint.pt"
    weights = torch.zeros(500_000)  # 2 MB
    save_checkpoint({"step": 0, "w": weights}, path)
    _killed_while_saving(path, stage, keep)
    state = load_checkpoint(path)  # never a refusal
    assert state["step"] == expected
    assert torch.equal(state["w"], weights + expected)
    assert not list(tmp_path.glob("*.sha256"))
    save_checkpoint({"step": 2, "w": weights}, path)  # a later save replaces a stale .tmp
    assert load_checkpoint(path)["step"] == 2 and not (tmp_path / "checkpoint.pt.tmp").exists()


@pytest.mark.slow
def test_kill_9_inside_trainer_checkpoints_then_resume_gives_the_uninterrupted_results(tmp_path):
    reference = make_trainer(tiny_config(outer=1), tmp_path / "reference").train()
    rng = random.Random(1)
    for attempt in range(3):
        run_dir = tmp_path / f"run{attempt}"
        kill_at = rng.randrange(1, 6)  # which checkpoint of the run
        delay = rng.uniform(0.0, 0.02)  # after it starts: inside torch.save, write or fsync

        def child(run_dir=run_dir, kill_at=kill_at, delay=delay):
            real, calls = trainer_module.save_checkpoint, []

            def save(state, path):
                calls.append(path)
                if len(calls) != kill_at:
                    return real(state, path)
                threading.Timer(delay, os.kill, (os.getpid(), signal.SIGKILL)).start()
                real(state, path)
                time.sleep(5)  # killed by now, if the write was faster than the timer

            trainer_module.save_checkpoint = save
            make_trainer(tiny_config(outer=1), run_dir).train()

        pid = _fork(child)
        _, status = os.waitpid(pid, 0)
        assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL
        assert not (run_dir / "results.json").exists()
        resumed = make_trainer(tiny_config(outer=1), run_dir)
        assert_same_results(resumed.train(), reference)
