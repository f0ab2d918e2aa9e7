import importlib.util
import json
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def report():
    spec = importlib.util.spec_from_file_location("report", REPO / "recipes" / "report.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["report"] = module
    spec.loader.exec_module(module)
    return module


def _run(two, joint, paired, random=-80.0):
    return {
        "two_stage_return": two,
        "joint_return": joint,
        "paired_difference": {"mean": paired, "stderr": 0.1},
        "bounds": {"random": {"mean": random}},
        "iterations": {"1": {"kappa": 1e-4}, "2": {"kappa": 2e-4}},
        "total_seconds": 600.0,
        "curves": {"it1/vae": {"train_loss": [1.0] * 1000}},
    }


def _write(path: Path, result: dict) -> None:
    path.mkdir(parents=True)
    (path / "results.json").write_text(json.dumps(result))


def test_table_is_aggregated_over_seeds_and_text_around_it_is_kept(report, tmp_path):
    runs = tmp_path / "runs"
    _write(runs / "joint" / "pendulum" / "seed0", _run(-70.0, -10.0, 60.0))
    _write(runs / "joint" / "pendulum" / "seed1", _run(-60.0, -20.0, 40.0))
    unfinished = _run(-50.0, -5.0, 45.0)
    del unfinished["joint_return"]
    _write(runs / "joint" / "pendulum" / "seed2", unfinished)
    (runs / "bounds" / "pendulum" / "seed0").mkdir(parents=True)
    (runs / "bounds" / "pendulum" / "seed0" / "bounds.json").write_text(
        '{"oracle": {"mean": -5.0}}'
    )
    doc = tmp_path / "results.md"
    doc.write_text(
        "# Results\n\nwritten by hand\n\n<!-- generated:begin -->\nold\n"
        "<!-- generated:end -->\n\nanalysis by hand\n"
    )
    report.main(["--runs", str(runs), "--results", str(tmp_path / "res"), "--doc", str(doc)])
    text = doc.read_text()
    assert "written by hand" in text and "analysis by hand" in text and "\nold\n" not in text
    row = next(line for line in text.splitlines() if line.startswith("| pendulum | 2 |"))
    # means over the two finished seeds; s.e. of (-70, -60) is 5
    assert "−65.00 ± 5.00" in row and "−15.00 ± 5.00" in row and "50.00 ± 10.00" in row
    # gap closed: (-65 + 80) / 75 = 0.20 and (-15 + 80) / 75 = 0.87
    assert "0.20 / 0.87" in row
    assert "| cartpole | 0 |" in text
    saved = json.loads((tmp_path / "res" / "pendulum" / "joint_seed1.json").read_text())
    assert "curves" not in saved and saved["joint_return"] == -20.0
    assert not (tmp_path / "res" / "pendulum" / "joint_seed2.json").exists()


def test_missing_runs_dir_is_named(report, tmp_path):
    with pytest.raises(SystemExit, match="not a directory"):
        report.main(["--runs", str(tmp_path / "nope")])


def test_runs_recorded_earlier_count_when_their_run_dirs_are_gone(report, tmp_path):
    runs, results = tmp_path / "runs", tmp_path / "res"
    _write(runs / "joint" / "cartpole" / "seed0", _run(-30.0, -20.0, 10.0))
    report.main(["--runs", str(runs), "--results", str(results), "--doc", str(tmp_path / "a.md")])
    # a later session: seed 0's run dir is gone, seed 1 is new; a reduced-budget record
    # (joint_sac20k_seed0.json) is not a Table 1 seed
    (runs / "joint" / "cartpole" / "seed0" / "results.json").unlink()
    _write(runs / "joint" / "cartpole" / "seed1", _run(-50.0, -40.0, 10.0))
    (results / "cartpole" / "joint_sac20k_seed0.json").write_text(json.dumps(_run(0.0, 0.0, 0.0)))
    doc = tmp_path / "b.md"
    report.main(["--runs", str(runs), "--results", str(results), "--doc", str(doc)])
    row = next(line for line in doc.read_text().splitlines() if line.startswith("| cartpole |"))
    assert (
        row.startswith("| cartpole | 2 |") and "−40.00 ± 10.00" in row and "−30.00 ± 10.00" in row
    )


def test_figures_come_from_the_lowest_finished_seed_that_has_them(report, tmp_path):
    runs, figures = tmp_path / "runs", tmp_path / "docs" / "figures"
    for seed in (4, 2):
        run_dir = runs / "joint" / "pendulum" / f"seed{seed}"
        (run_dir / "figures").mkdir(parents=True)
        (run_dir / "figures" / "it2_evaluation_trajectories.png").write_bytes(
            f"seed {seed}".encode()
        )
        (run_dir / "results.json").write_text("{}")
    running = runs / "joint" / "pendulum" / "seed0" / "figures"  # no results.json yet
    running.mkdir(parents=True)
    for name in ("it1_evaluation_trajectories.png", "it2_evaluation_trajectories.png"):
        (running / name).write_bytes(b"seed 0")
    lines = report.copy_figures(runs, figures)
    assert (figures / "fig7_joint_trajectories.png").read_bytes() == b"seed 2"
    assert any("fig7_joint_trajectories.png" in line and "seed 2" in line for line in lines)
    assert not (figures / "fig6_two_stage_trajectories.png").exists()
