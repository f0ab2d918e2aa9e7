"""One run per run directory (issue 17): a second run stops at once naming the holder's pid."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import pytest

from conftest import REPO, TINY_OVERRIDES, compose_joint
from iwvi.utils.runlock import LOCK_FILE, RunLock, RunLockedError
from joint_opt import run as run_recipe


def test_a_second_run_stops_at_once_naming_the_holder_and_a_kill_releases_it(tmp_path):
    run_dir = tmp_path / "run"
    read_end, write_end = os.pipe()
    holder = os.fork()
    if holder == 0:  # the first run: holds the lock until killed
        try:
            RunLock(run_dir).__enter__()
            os.write(write_end, b"held")
            time.sleep(600)
        finally:
            os._exit(0)
    try:
        assert os.read(read_end, 4) == b"held"
        cfg = compose_joint(f"run_dir={run_dir}", *TINY_OVERRIDES, "logger.backend=none")
        with pytest.raises(RunLockedError, match=re.escape(f"(pid {holder})")):
            run_recipe(cfg)
        # refused before any work: no config record, no data, no checkpoint
        assert sorted(p.name for p in run_dir.iterdir()) == [LOCK_FILE]
        assert os.waitpid(holder, os.WNOHANG) == (0, 0)  # the holder is unharmed
    finally:
        os.kill(holder, signal.SIGKILL)  # the OS releases the lock
        os.waitpid(holder, 0)
    with RunLock(run_dir) as lock:
        assert lock.path.read_text().strip() == str(os.getpid())
    assert lock.path.read_text() == ""  # released, no stale pid


@pytest.mark.slow
def test_two_concurrent_recipe_runs_on_one_directory(tmp_path):
    run_dir = tmp_path / "run"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, str(REPO / "recipes" / "joint_opt.py"), f"run_dir={run_dir}"]
    cmd += [*TINY_OVERRIDES, "logger.backend=none"]
    first = subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    lock = run_dir / LOCK_FILE
    deadline = time.time() + 120
    while not (lock.exists() and lock.read_text().strip()) and time.time() < deadline:
        time.sleep(0.05)
    second = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert first.poll() is None, "the first run ended before the second started"
    assert second.returncode != 0
    assert f"is in use by another run (pid {first.pid})" in second.stderr
    _, err = first.communicate(timeout=600)
    assert first.returncode == 0, err[-2000:]
    done = re.findall(r"\[\d+/\d+\] (\S+) done", err)
    assert len(done) == len(set(done)) and done[-1] == "it2/evaluation"  # each phase once
    assert (run_dir / "results.json").exists()
