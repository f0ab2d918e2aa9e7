"""Sweeps: recipes/joint_opt.py as a Hydra multirun through the joblib and Ray launchers.

Each test runs a 2-job multirun (seed=0,1) at the tiny budgets of the recipe tests and checks
both results, where each job ran and the threads it ran with. The Ray test starts a real Ray
cluster on 127.0.0.1, attaches the launcher to it (hydra/launcher=ray_cluster) and stops it
afterwards; it needs the `sweep` extra (pip install -e .[sweep]) and is skipped without it.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import re
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from conftest import REPO, TINY_OVERRIDES
from iwvi.utils.threads import available_cores

SEEDS = (0, 1)
THREADS = re.compile(
    r"threads=(\S+): (\d+) for the SAC updates, (\d+) for everything else.*"
    r"OMP_NUM_THREADS=(\S+), pid (\d+)"
)
RAY_MISSING = not all(
    importlib.util.find_spec(name) is not None
    for name in ("ray", "hydra_plugins.hydra_ray_launcher")
)


def _multirun(tmp_path: Path, env: dict, *launcher: str) -> tuple[int, str, int]:
    """Runs the sweep; returns its exit code, its stdout + stderr and the driver's pid."""
    cmd = [
        sys.executable,
        str(REPO / "recipes" / "joint_opt.py"),
        "-m",
        f"seed={','.join(map(str, SEEDS))}",
        f"run_dir={tmp_path}/runs/${{task}}/seed${{seed}}",
        f"hydra.sweep.dir={tmp_path}/multirun",
        *TINY_OVERRIDES,
        *launcher,
    ]
    proc = subprocess.Popen(
        cmd, env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    output, _ = proc.communicate(timeout=900)
    return proc.returncode, output, proc.pid


def _check_jobs(tmp_path: Path, output: str, driver_pid: int) -> list[int]:
    """Both results.json complete and each job's own; returns the pids the jobs ran in."""
    per_task, pids = {}, []
    for seed in SEEDS:
        run_dir = tmp_path / "runs" / "pendulum" / f"seed{seed}"
        results = json.loads((run_dir / "results.json").read_text())
        final = results["iterations"]["2"]["eval"]
        assert results["joint_return"] == final["mean"]
        assert results["two_stage_return"] == results["iterations"]["1"]["eval"]["mean"]
        assert len(final["per_task"]) == 4  # eval.num_tasks of the tiny budget
        assert all(math.isfinite(v) for v in [*final["per_task"], results["two_stage_return"]])
        assert OmegaConf.load(run_dir / "run_config.yaml").seed == seed
        per_task[seed] = final["per_task"]

        job_log = tmp_path / "multirun" / "joint" / "pendulum" / f"seed{seed}" / "joint_opt.log"
        match = THREADS.search(job_log.read_text())
        assert match, f"no thread report in {job_log}"
        setting, update_threads, other_threads, omp_threads, pid = match.groups()
        # threads=auto shares the cores among the jobs side by side (2 here)
        share = str(max(1, available_cores() // 2))
        assert setting == "auto" and (update_threads, other_threads) == (share, "1"), match.group(0)
        assert omp_threads == "1", match.group(0)
        pids.append(int(pid))
    assert per_task[0] != per_task[1]  # each job got its own seed's data and tasks
    assert driver_pid not in pids, "a job ran in the driver, not in a launcher worker"
    return pids


@pytest.mark.slow
def test_joblib_multirun_two_workers_then_rerun_skips_finished(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    launcher = ("hydra/launcher=joblib", "hydra.launcher.n_jobs=2")
    code, output, driver = _multirun(tmp_path, env, *launcher)
    assert code == 0, output[-4000:]
    assert "Joblib.Parallel(n_jobs=2" in output and "is launching 2 jobs" in output
    _check_jobs(tmp_path, output, driver)
    assert "it2/evaluation done in" in output  # the phases report here when they run
    assert re.search(r"it1/planning done in [\d.]+s  \(updates in (bf16|fp32)\)", output)

    checkpoints = {
        seed: (tmp_path / "runs" / "pendulum" / f"seed{seed}" / "checkpoint.pt").read_bytes()
        for seed in SEEDS
    }
    code, output, _ = _multirun(tmp_path, env, *launcher)  # the same sweep again
    assert code == 0, output[-4000:]
    assert " done in " not in output, "a finished run ran a phase again"
    for seed, before in checkpoints.items():
        assert (tmp_path / "runs" / "pendulum" / f"seed{seed}" / "checkpoint.pt").read_bytes() == (
            before
        )


def _free_ports(count: int) -> list[int]:
    sockets = [socket.socket() for _ in range(count)]
    try:
        for s in sockets:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in sockets]
    finally:
        for s in sockets:
            s.close()


@pytest.mark.slow
@pytest.mark.skipif(
    RAY_MISSING,
    reason="ray / hydra-ray-launcher not installed: extra `sweep` (pip install -e .[sweep]; "
    "make test installs it)",
)
def test_ray_multirun_on_a_local_cluster(tmp_path):
    port, client_port, dashboard_port, agent_port = _free_ports(4)
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env.update(
        RAY_AUTH_TOKEN=secrets.token_hex(32),  # Ray >= 2.52 refuses clusters without a token
        RAY_USAGE_STATS_ENABLED="0",
        RAY_DEDUP_LOGS="0",
        PYTHONUNBUFFERED="1",
    )
    # The cluster's own environment has no thread settings: the launcher config brings them.
    cluster_env = {k: v for k, v in env.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    temp_dir = tempfile.mkdtemp(prefix="ray-", dir="/tmp")  # short: Ray's unix sockets live here
    head_log = tmp_path / "ray_head.log"
    with open(head_log, "w") as log:
        head = subprocess.Popen(
            [
                str(Path(sys.executable).with_name("ray")),
                "start",
                "--head",
                "--block",
                "--node-ip-address=127.0.0.1",
                f"--port={port}",
                "--num-cpus=2",
                f"--ray-client-server-port={client_port}",
                f"--dashboard-port={dashboard_port}",
                f"--dashboard-agent-listen-port={agent_port}",
                "--include-dashboard=false",
                "--disable-usage-stats",
                f"--temp-dir={temp_dir}",
            ],
            env=cluster_env,
            cwd=temp_dir,  # Ray workers run here, not in the driver's directory
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # the head, its raylet and its workers: one process group
        )
    try:
        deadline = time.monotonic() + 180
        while "Ray runtime started" not in head_log.read_text():
            assert head.poll() is None, f"ray start failed:\n{head_log.read_text()[-3000:]}"
            assert time.monotonic() < deadline, "the Ray head did not start"
            time.sleep(0.5)

        code, output, driver = _multirun(
            tmp_path,
            env,
            "hydra/launcher=ray_cluster",
            f"hydra.launcher.ray.init.address=127.0.0.1:{port}",
        )
        assert code == 0, output[-4000:]
        assert "Connecting to existing Ray cluster" in output  # not a private ray.init() one
        pids = _check_jobs(tmp_path, output, driver)
        for pid in pids:  # Ray prefixes a task's output with its worker's pid
            assert f"_run_job pid={pid})" in output
    finally:
        head.send_signal(signal.SIGTERM)  # `ray start --block` drains and stops its processes
        try:
            head.wait(timeout=90)
        except subprocess.TimeoutExpired:
            pass
        try:
            os.killpg(head.pid, signal.SIGKILL)  # anything of this cluster still alive
        except ProcessLookupError:
            pass
        head.wait()
        shutil.rmtree(temp_dir, ignore_errors=True)
