"""Datasets (issue 17): no pickles, read-only, sizes checked first, atomic saves."""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import random
import re
import signal
import time

import pytest

from conftest import TINY_OVERRIDES, Payload, compose_joint
from iwvi.data import DatasetError, collect_offline_dataset, load_dataset, save_dataset
from iwvi.tasks import ViscousPendulum
from joint_opt import run as run_recipe


@pytest.fixture(scope="module")
def data():
    return collect_offline_dataset(ViscousPendulum(), num_tasks=6, num_transitions=30, seed=0)


def fingerprint(path) -> dict[str, tuple[int, str]]:
    """Every file under ``path``: size and SHA-256."""
    return {
        str(p.relative_to(path)): (p.stat().st_size, hashlib.sha256(p.read_bytes()).hexdigest())
        for p in sorted(path.rglob("*"))
        if p.is_file()
    }


def plant_pickled_field(path, marker) -> None:
    """A non-tensor field stored as TensorDict stores one it cannot write as JSON."""
    meta = json.loads((path / "meta.json").read_text())
    meta["evil"] = {"type": "NonTensorData"}
    (path / "meta.json").write_text(json.dumps(meta))
    (path / "evil").mkdir()
    (path / "evil" / "meta.json").write_text(
        json.dumps(
            {
                "_type": "<class 'tensordict.tensorclass.NonTensorData'>",
                "_metadata": None,
                "_is_non_tensor": True,
            }
        )
    )
    (path / "evil" / "other.pickle").write_bytes(pickle.dumps({"data": Payload(marker)}))


def test_a_planted_pickled_field_is_refused_and_runs_nothing(data, tmp_path):
    path = save_dataset(data, tmp_path / "ds")
    marker = tmp_path / "marker"
    plant_pickled_field(path, marker)
    with pytest.raises(DatasetError, match="key 'evil' is not a plain tensor"):
        load_dataset(path, ViscousPendulum())
    assert not marker.exists()
    # through the recipe's data.path, as a user would be handed it
    overrides = [*TINY_OVERRIDES, "logger.backend=none"]
    cfg = compose_joint(f"run_dir={tmp_path / 'run'}", f"data.path={path}", *overrides)
    with pytest.raises(DatasetError, match="key 'evil' is not a plain tensor"):
        run_recipe(cfg)
    assert not marker.exists()


@pytest.mark.parametrize(
    ("file", "key", "cut"),
    [
        ("observation.memmap", "observation", 0.5),  # truncated
        ("next/reward.memmap", "next/reward", 0.0),  # 0 bytes
        ("task_index.memmap", "task_index", None),  # missing
        ("action.memmap", "action", 1.5),  # longer than meta.json says
    ],
)
def test_short_long_or_missing_files_are_named_and_left_unchanged(data, tmp_path, file, key, cut):
    path = save_dataset(data, tmp_path / "ds")
    target = path / file
    full = target.stat().st_size
    if cut is None:
        target.unlink()
        message = f"key {key!r}: file {str(target)!r} is missing; expected {full} bytes"
    else:
        size = int(full * cut)
        blob = target.read_bytes()
        target.write_bytes((blob * 2)[:size])
        message = f"key {key!r}: file {str(target)!r} has {size} bytes; expected {full} bytes"
    before = fingerprint(path)
    with pytest.raises(DatasetError, match=re.escape(message)):
        load_dataset(path, ViscousPendulum())
    assert fingerprint(path) == before  # no file grew, shrank, changed or appeared


def test_loading_only_reads(data, tmp_path):
    path = save_dataset(data, tmp_path / "ds", info={"seed": 0})
    before = fingerprint(path)
    loaded, info = load_dataset(path, ViscousPendulum())
    assert (loaded == data).all() and info == {"seed": 0}
    loaded["observation"].add_(1.0)  # in memory: the files are not mapped
    assert fingerprint(path) == before


def test_a_directory_without_meta_is_named(tmp_path):
    (tmp_path / "ds").mkdir()
    (tmp_path / "ds" / "observation.memmap").write_bytes(b"\0" * 8)
    with pytest.raises(DatasetError, match=r"has no meta\.json"):
        load_dataset(tmp_path / "ds")


def test_an_interrupted_save_leaves_nothing_half_written(data, tmp_path, monkeypatch):
    path = tmp_path / "ds"

    def fail(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(type(data), "memmap", fail)  # Ctrl-C while the tensors are written
    with pytest.raises(KeyboardInterrupt):
        save_dataset(data, path)
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []
    save_dataset(data, path)
    save_dataset(data[:3], path, overwrite=True)  # replaced whole
    assert load_dataset(path)[0].batch_size == (3, 30)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_kill_9_while_saving_leaves_no_dataset_or_a_whole_one(tmp_path):
    big = collect_offline_dataset(ViscousPendulum(), num_tasks=100, num_transitions=200, seed=0)
    save_seconds = float("inf")  # kills land within a save's time on this machine
    for timed in ("timed0", "timed1"):  # the faster of two (the first pays for warm-up)
        start = time.perf_counter()
        save_dataset(big, tmp_path / timed)
        save_seconds = min(save_seconds, time.perf_counter() - start)
    rng = random.Random(0)
    outcomes = set()
    for attempt in range(6):
        path = tmp_path / f"ds{attempt}"
        pid = os.fork()
        if pid == 0:
            try:
                save_dataset(big, path)
            finally:
                os._exit(0)
        time.sleep(rng.uniform(0.0, 0.5) * save_seconds)
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        if path.exists():
            outcomes.add("whole")
            assert load_dataset(path)[0].batch_size == (100, 200)
        else:
            outcomes.add("absent")
            save_dataset(big, path)  # the rerun saves it, and clears the dead save's leftovers
        assert (
            sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(f".{path.name}.")) == []
        )
    assert "absent" in outcomes
