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

from iwvi.trainers import trainer as trainer_module
from iwvi.trainers.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from test_reliability import assert_same_results
from test_trainer import make_trainer, tiny_config


class Payload:
    """Unpickling this creates ``marker``: what a planted file would do to whoever opens it."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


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


def test_kill_9_at_random_instants_while_writing_leaves_the_previous_or_the_new(tmp_path):
    path = tmp_path / "checkpoint.pt"
    weights = torch.randn(500_000)  # 2 MB: a kill lands inside serialising, writing or syncing
    read_end, write_end = os.pipe()

    def writer():
        os.close(read_end)
        for step in range(1, 1_000_000):
            os.write(write_end, f"start {step}\n".encode())
            save_checkpoint({"step": step, "w": weights + step}, path)
            os.write(write_end, f"done {step}\n".encode())

    save_checkpoint({"step": 0, "w": weights}, path)
    rng = random.Random(0)
    mid_write = 0
    for _ in range(20):
        pid = _fork(writer)
        time.sleep(rng.uniform(0.005, 0.15))
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        os.set_blocking(read_end, False)
        try:
            log = os.read(read_end, 1 << 20).decode().split()
        except BlockingIOError:
            log = []
        events = list(zip(log[::2], log[1::2], strict=False))  # a kill may cut the last line
        started = [int(s) for kind, s in events if kind == "start" and s.isdigit()]
        done = [int(s) for kind, s in events if kind == "done" and s.isdigit()]
        state = load_checkpoint(path)  # never a refusal
        step = state["step"]
        if started:
            last_done = done[-1] if done else 0
            assert step in (last_done, started[-1]), (step, last_done, started[-1])
            mid_write += started[-1] != last_done
        assert torch.equal(state["w"], weights + step)
        save_checkpoint({"step": 0, "w": weights}, path)  # the next try starts from step 0
    assert not list(tmp_path.glob("*.sha256"))
    assert mid_write >= 15, mid_write  # most kills landed inside save_checkpoint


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
