import importlib.util
import itertools
import json
import re
import shutil
import sys
from pathlib import Path

import pytest

from conftest import REPO


@pytest.fixture(scope="module")
def report():
    spec = importlib.util.spec_from_file_location("report", REPO / "recipes" / "report.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["report"] = module
    spec.loader.exec_module(module)
    return module


def _pages(docs: Path) -> str:
    """Every results page the report wrote under ``docs``, front page first."""
    pages = [docs / "results.md", *sorted((docs / "results").glob("*.md"))]
    return "\n".join(p.read_text() for p in pages if p.exists())


def _run(two, joint, paired, random=-80.0, stderr=0.1):
    return {
        "two_stage_return": two,
        "joint_return": joint,
        "paired_difference": {"mean": paired, "stderr": stderr},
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
    doc = tmp_path / "results" / "table1.md"
    doc.parent.mkdir()
    doc.write_text(
        "# Table 1\n\nwritten by hand\n\n<!-- generated:begin tables -->\nold\n"
        "<!-- generated:end tables -->\n\nanalysis by hand\n"
    )
    report.main(["--runs", str(runs), "--results", str(tmp_path / "res"), "--docs", str(tmp_path)])
    text = doc.read_text()
    assert "written by hand" in text and "analysis by hand" in text and "\nold\n" not in text
    assert text.count("<!-- generated:begin tables -->") == 1
    row = next(line for line in text.splitlines() if line.startswith("| pendulum | 2 |"))
    # means over the two finished seeds; s.e. of (-70, -60) is 5
    assert "−65.00 ± 5.00" in row and "−15.00 ± 5.00" in row and "50.00 ± 10.00" in row
    # gap closed: (-65 + 80) / 75 = 0.20 and (-15 + 80) / 75 = 0.87
    assert "0.20 / 0.87" in row
    assert "| cartpole | 0 |" in text
    # a preset=default run is recorded under results/default/<task>/
    saved = json.loads((tmp_path / "res" / "default" / "pendulum" / "joint_seed1.json").read_text())
    assert "curves" not in saved and saved["joint_return"] == -20.0
    assert not (tmp_path / "res" / "default" / "pendulum" / "joint_seed2.json").exists()
    assert not (tmp_path / "res" / "pendulum" / "joint_seed1.json").exists()
    assert "archive" not in (tmp_path / "res").iterdir().__next__().name  # nothing archived


def test_missing_runs_dir_is_named(report, tmp_path):
    with pytest.raises(SystemExit, match="not a directory"):
        report.main(["--runs", str(tmp_path / "nope")])


def test_runs_recorded_earlier_count_when_their_run_dirs_are_gone(report, tmp_path):
    runs, results = tmp_path / "runs", tmp_path / "res"
    _write(runs / "joint" / "cartpole" / "seed0", _run(-30.0, -20.0, 10.0))
    report.main(["--runs", str(runs), "--results", str(results), "--docs", str(tmp_path)])
    # a later session: seed 0's run dir is gone, seed 1 is new; a reduced-budget record
    # (joint_sac20k_seed0.json) is not a Table 1 seed
    (runs / "joint" / "cartpole" / "seed0" / "results.json").unlink()
    _write(runs / "joint" / "cartpole" / "seed1", _run(-50.0, -40.0, 10.0))
    (results / "default" / "cartpole" / "joint_sac20k_seed0.json").write_text(
        json.dumps(_run(0.0, 0.0, 0.0))
    )
    doc = tmp_path / "b.md"
    report.main(["--runs", str(runs), "--results", str(results), "--docs", str(doc.parent)])
    row = next(line for line in _pages(doc.parent).splitlines() if line.startswith("| cartpole |"))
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
    lines = report.copy_figures([runs], figures)
    assert (figures / "fig7_joint_trajectories.png").read_bytes() == b"seed 2"
    assert any("fig7_joint_trajectories.png" in line and "seed 2" in line for line in lines)
    assert not (figures / "fig6_two_stage_trajectories.png").exists()


def test_the_joint_figure_is_the_iteration_the_run_returned(report, tmp_path):
    runs, figures = tmp_path / "runs", tmp_path / "figures"
    run_dir = runs / "joint" / "cartpole" / "seed0"
    (run_dir / "figures").mkdir(parents=True)
    for k in range(1, 6):
        (run_dir / "figures" / f"it{k}_evaluation_trajectories.png").write_bytes(f"it{k}".encode())
    (run_dir / "results.json").write_text(json.dumps({"joint_iteration": 5}))
    lines = report.copy_figures([runs], figures)
    assert (figures / "cartpole_joint_trajectories.png").read_bytes() == b"it5"
    assert (figures / "cartpole_two_stage_trajectories.png").read_bytes() == b"it1"
    assert any("`it5_evaluation_trajectories.png`" in line for line in lines)


def test_a_later_report_from_higher_seeds_keeps_a_figure_copied_from_a_lower_one(report, tmp_path):
    figures = tmp_path / "figures"

    def runs_with(seed):
        runs = tmp_path / f"runs{seed}"
        run_dir = runs / "joint" / "pendulum" / f"seed{seed}"
        (run_dir / "figures").mkdir(parents=True)
        (run_dir / "figures" / "it2_evaluation_trajectories.png").write_bytes(f"{seed}".encode())
        (run_dir / "results.json").write_text("{}")
        return runs

    report.copy_figures([runs_with(1)], figures)
    lines = report.copy_figures([runs_with(3)], figures)  # its runs folder lacks seed 1
    assert (figures / "fig7_joint_trajectories.png").read_bytes() == b"1"
    assert any("fig7_joint_trajectories.png" in line and "seed 1" in line for line in lines)
    report.copy_figures([runs_with(0)], figures)  # a lower seed replaces it
    assert (figures / "fig7_joint_trajectories.png").read_bytes() == b"0"


def test_each_study_s_figures_get_its_name(report, tmp_path):
    runs, figures = tmp_path / "runs", tmp_path / "figures"
    for study in ("paper", "shift_pendulum_down_weak"):
        run_dir = runs / "policy_evaluation" / study / "pendulum" / "seed1"
        (run_dir / "figures").mkdir(parents=True)
        (run_dir / "figures" / "fig3_log_w.png").write_bytes(study.encode())
        (run_dir / "results.json").write_text("{}")
    report.copy_figures([runs], figures)
    assert (figures / "fig3_log_w_paper.png").read_bytes() == b"paper"
    assert (
        figures / "fig3_log_w_shift_pendulum_down_weak.png"
    ).read_bytes() == b"shift_pendulum_down_weak"
    assert not (figures / "fig3_log_w.png").exists()  # no preset=default run


def test_a_recorded_regime_s_figures_stay_listed_when_its_runs_are_elsewhere(report, tmp_path):
    runs, figures = tmp_path / "runs", tmp_path / "figures"
    (runs / "joint").mkdir(parents=True)
    figures.mkdir()
    (figures / "fig3_log_w_shift_x.png").write_bytes(b"made from another runs folder")
    listed = "\n".join(report.copy_figures([runs], figures, ("shift_x",)))
    assert "fig3_log_w_shift_x.png" in listed and "an earlier report's" in listed
    assert "fig3_log_w_shift_x.png" not in "\n".join(report.copy_figures([runs], figures))


def _policy_run(mae_standard, mae_iw):
    pred = {"return_mae": mae_standard, "return_rmse": mae_standard + 1.0}
    iw = {"return_mae": mae_iw, "return_rmse": mae_iw + 1.0}
    return {"prediction": {"standard_vi": pred, "iw_vi": iw}, "curves": {}}


def _section(text: str, heading: str) -> list[str]:
    """The lines of ``text`` from ``heading`` to the next heading of the same or a higher level."""
    lines = text.splitlines()
    start = lines.index(heading)
    level = heading.split(" ")[0]
    rest = lines[start + 1 :]
    end = next(
        (
            i
            for i, line in enumerate(rest)
            if line.startswith("#") and len(line.split(" ")[0]) <= len(level)
        ),
        len(rest),
    )
    return rest[:end]


def test_paper_preset_and_shift_regime_runs_get_their_own_tables(report, tmp_path):
    runs, results, doc = tmp_path / "runs", tmp_path / "res", tmp_path / "r.md"
    _write(runs / "joint" / "pendulum" / "seed0", _run(-10.0, -9.0, 1.0))
    _write(runs / "joint" / "paper" / "pendulum" / "seed3", _run(-54.0, -12.0, 42.0))
    _write(runs / "joint" / "shift_a0.3" / "cartpole" / "seed1", _run(-40.0, -30.0, 10.0))
    _write(runs / "joint" / "previous" / "cartpole" / "seed0", _run(0.0, 0.0, 0.0))  # no regime
    _write(runs / "policy_evaluation" / "paper" / "pendulum" / "seed2", _policy_run(3.0, 2.0))
    _write(runs / "policy_evaluation" / "shift_a0.3" / "pendulum" / "seed0", _policy_run(5.0, 1.0))
    report.main(["--runs", str(runs), "--results", str(results), "--docs", str(doc.parent)])
    assert (results / "paper" / "pendulum" / "joint_seed3.json").exists()
    assert (results / "shift_a0.3" / "cartpole" / "joint_seed1.json").exists()
    assert (results / "paper" / "pendulum" / "policy_evaluation_seed2.json").exists()
    assert (results / "shift_a0.3" / "pendulum" / "policy_evaluation_seed0.json").exists()
    # any study folder of the runs is collected under its name, and is no shift regime
    assert (results / "previous" / "cartpole" / "joint_seed0.json").exists()
    text = _pages(doc.parent)
    default = "\n".join(_section(text, "### Table 1, preset=default"))
    assert "| pendulum | 1 |" in default and "−54.00" not in default
    paper = "\n".join(_section(text, "### Table 1, preset=paper"))
    assert "| pendulum | 1 | −80.00 | −54.00 | **−12.00** | +42.00 | 1 / 0 / 0 |" in paper
    assert "−53.99 / −11.26" in paper and "| cartpole | 0 |" in paper
    assert "| pendulum | 3 | −54.00 | −12.00 | +42.00 ± 0.10 | joint better |" in paper
    shift = "\n".join(_section(text, "### Covariate shift, regime `shift_a0.3`"))
    assert "| cartpole | 1 | −80.00 | −40.00 | **−30.00** | +10.00 | 1 / 0 / 0 |" in shift
    assert "−58.49" not in shift  # the paper's numbers only beside the two Table 1s
    assert "| pendulum |" not in shift  # a regime lists only the tasks it was run on
    assert "### Covariate shift, regime `previous`" not in text
    # the policy evaluation: preset=default not run yet, then paper, then the regime
    policy = (doc.parent / "results" / "policy-evaluation.md").read_text().splitlines()
    assert policy.index("### Policy evaluation, preset=paper") < policy.index(
        "### Policy evaluation, regime `shift_a0.3`"
    )
    assert policy[policy.index("### Policy evaluation, preset=default") + 2].startswith(
        "Not run yet"
    )
    assert "| 2 | 3.00 | 2.00 | 4.00 / 3.00 | — | — |" in policy
    assert "| 0 | 5.00 | 1.00 | 6.00 / 2.00 | — | — |" in policy


def _archive(results: Path, study: str, title: str, note: str) -> Path:
    folder = results / "archive" / study
    (folder / "pendulum").mkdir(parents=True)
    (folder / "README.md").write_text(f"# {title}\n\n{note}\nstill the note.\n\nMore.\n")
    return folder / "pendulum"


def test_archived_runs_are_reported_on_the_archive_page_only(report, tmp_path):
    runs, results = tmp_path / "runs", tmp_path / "res"
    _write(runs / "joint" / "pendulum" / "seed1", _run(-10.0, -9.0, 1.0))  # a current run
    old = _archive(results, "before_x", "Before the x loop", "Made before the x loop.")
    for seed, paired in ((0, -2.0), (3, -0.5)):
        (old / f"joint_seed{seed}.json").write_text(json.dumps(_run(-10.0, -10.0 + paired, paired)))
    (old / "policy_evaluation_seed0.json").write_text(json.dumps(_policy_run(7.0, 8.0)))
    report.main(["--runs", str(runs), "--results", str(results), "--docs", str(tmp_path)])
    current = "\n".join(
        (tmp_path / "results" / p).read_text() for p in ("table1.md", "policy-evaluation.md")
    )
    assert "| pendulum | 1 |" in current and "−2.00" not in current and "7.00" not in current
    archive = (tmp_path / "results" / "archive.md").read_text()
    table = _section(archive, "### Table 1, Before the x loop")
    # the note is the README's first paragraph, one line
    assert table[1] == "Made before the x loop. still the note."
    assert any(line.startswith("| pendulum | 2 |") for line in table)
    assert "| 0 | 7.00 | 8.00 | 8.00 / 9.00 | — | — |" in "\n".join(
        _section(archive, "### Policy evaluation, Before the x loop")
    )
    # nothing is collected into the archive
    assert not (results / "archive" / "before_x" / "pendulum" / "joint_seed1.json").exists()


def test_the_policy_table_pairs_the_two_errors_per_task(report, tmp_path):
    run = _policy_run(2.0, 1.0)
    real = [-30.0, -20.0, -10.0]
    run["prediction"]["standard_vi"] |= {"real_return": real, "predicted_return": [-28, -22, -7]}
    run["prediction"]["iw_vi"] |= {"real_return": real, "predicted_return": [-29, -21, -11]}
    path = tmp_path / "default" / "pendulum" / "policy_evaluation_seed0.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(run))
    row = next(line for line in report.policy_table(tmp_path, "default") if line.startswith("| 0 "))
    # |errors| (2, 2, 3) against (1, 1, 1): cut 1, 1, 2, mean 1.33, s.e. 0.33: beyond 2 s.e.
    assert "| +1.33 ± 0.33 (IW better) |" in row


def test_studies_without_results_say_not_run_yet(report, tmp_path):
    lines = report.joint_table(tmp_path, "paper", "### t") + report.policy_evaluation(tmp_path)
    not_run = [line for line in lines if line.startswith("Not run yet")]
    # Table 1 at preset=paper, policy evaluation at both presets
    assert len(not_run) == 3
    assert "Not run yet (no `results/paper/<task>/joint_seed<k>.json`)." in not_run


@pytest.mark.parametrize(
    ("mean", "stderr", "expected"),
    [
        (0.5, 0.2, "joint better"),
        (0.4, 0.2, "tie"),  # exactly 2 s.e.: not beyond
        (-0.39, 0.2, "tie"),
        (-0.41, 0.2, "joint worse"),
    ],
)
def test_per_seed_verdict_is_beyond_two_standard_errors(report, mean, stderr, expected):
    assert report.verdict(mean, stderr) == expected


def test_verdict_counts_and_sentence_over_seeds(report, tmp_path):
    results = tmp_path / "res"
    for seed, (paired, stderr) in enumerate([(1.0, 0.1), (0.1, 0.1), (-1.0, 0.1), (0.3, 0.1)]):
        path = results / "pendulum" / f"joint_seed{seed}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(_run(-10.0, -10.0 + paired, paired, stderr=stderr)))
    lines = report.joint_table(results, "", "### t")
    row = next(line for line in lines if line.startswith("| pendulum | 4 |"))
    assert "| 2 / 1 / 1 |" in row
    assert (
        "- pendulum: joint better on 2 of 4 seeds, tie on 1, worse on 1; "
        "mean paired +0.10 ± 0.41." in lines
    )
    per_seed = lines[lines.index("Per seed:") :]
    verdicts = [line.split(" | ")[5] for line in per_seed if line.startswith("| pendulum | ")]
    assert verdicts == ["joint better", "tie", "joint worse", "joint better"]


def test_oracle_is_the_mean_over_its_seeds(report, tmp_path):
    runs, results = tmp_path / "runs", tmp_path / "res"
    _write(runs / "joint" / "pendulum" / "seed0", _run(-20.0, -10.0, 10.0, random=-85.0))
    for seed, value in enumerate([-6.0, -5.0, -4.0]):
        (runs / "bounds" / "pendulum" / f"seed{seed}").mkdir(parents=True)
        bounds = {"oracle": {"mean": value}, "random": {"mean": -85.0}}
        (runs / "bounds" / "pendulum" / f"seed{seed}" / "bounds.json").write_text(
            json.dumps(bounds)
        )
    report.collect(runs, results)
    assert sorted(p.name for p in (results / "oracle" / "pendulum").glob("bounds_*")) == [
        "bounds_seed0.json",
        "bounds_seed1.json",
        "bounds_seed2.json",
    ]
    mean, se, n = report.oracle(results, "default", "pendulum")  # falls back to results/<task>
    assert (mean, n) == (-5.0, 3) and se == pytest.approx(1 / 3**0.5)
    row = next(
        line
        for line in report.joint_table(results, "default", "### t")
        if "| pendulum | 1 |" in line
    )
    # gap closed with the mean oracle: (-20 + 85) / 80 = 0.81 and (-10 + 85) / 80 = 0.94
    assert "| −5.00 ± 0.58 (3 seeds) | 0.81 / 0.94 |" in row
    # a study without its own oracle uses results/<task>'s; one with its own uses it
    assert report.oracle(results, "shift_x", "pendulum")[2] == 3
    (results / "paper" / "pendulum").mkdir(parents=True)
    (results / "paper" / "pendulum" / "bounds_seed0.json").write_text('{"oracle": {"mean": -7.0}}')
    assert report.oracle(results, "paper", "pendulum")[::2] == (-7.0, 1)


def test_runs_of_another_family_variant_get_no_shared_oracle(report, tmp_path):
    results = tmp_path / "res"
    (results / "oracle" / "cartpole").mkdir(parents=True)
    (results / "oracle" / "cartpole" / "bounds_seed0.json").write_text(
        '{"oracle": {"mean": -20.0}}'
    )
    for task, variant in (("cartpole", "authors"), ("pendulum", "authors")):
        run = _run(-30.0, -25.0, 5.0) | {"provenance": {"config": {"variant": variant}}}
        (results / "paper" / task).mkdir(parents=True)
        (results / "paper" / task / "joint_seed0.json").write_text(json.dumps(run))
    (results / "oracle" / "pendulum").mkdir(parents=True)
    (results / "oracle" / "pendulum" / "bounds_seed0.json").write_text(
        '{"oracle": {"mean": -10.0}}'
    )
    rows = {
        task: next(
            line
            for line in report.joint_table(results, "paper", "### t")
            if f"| {task} | 1 |" in line
        )
        for task in ("cartpole", "pendulum")
    }
    # the authors' cart-pole is another family than the paper's the oracle ran on: no gap
    assert rows["cartpole"].endswith("| 1 / 0 / 0 | — | — |")
    # the authors' pendulum is the paper's: the shared oracle applies, (-30 + 80) / 70 = 0.71
    assert "| −10.00 (1 seed) | 0.71 / 0.79 |" in rows["pendulum"]
    (results / "paper" / "cartpole" / "bounds_seed0.json").write_text('{"oracle": {"mean": -18.0}}')
    assert report.oracle(results, "paper", "cartpole", shared=False)[::2] == (-18.0, 1)


def test_a_policy_below_random_closes_a_negative_share_with_a_minus_sign(report, tmp_path):
    runs, results = tmp_path / "runs", tmp_path / "res"
    _write(runs / "joint" / "cartpole" / "seed0", _run(-70.0, -82.0, -12.0, random=-80.0))
    (runs / "bounds" / "cartpole" / "seed0").mkdir(parents=True)
    (runs / "bounds" / "cartpole" / "seed0" / "bounds.json").write_text(
        '{"oracle": {"mean": -20.0}}'
    )
    report.collect(runs, results)
    row = next(
        line
        for line in report.joint_table(results, "default", "### t")
        if "| cartpole | 1 |" in line
    )
    # (-70 + 80) / 60 = 0.17 and (-82 + 80) / 60 = -0.03, written like every other number
    assert "| 0.17 / −0.03 |" in row


def test_model_error_and_mm_step_per_seed_or_a_dash(report, tmp_path):
    old = _run(-10.0, -9.0, 1.0)  # an older result: no return_error, no MM step
    new = _run(-10.0, -9.0, 1.0)
    new["iterations"]["1"]["return_error"] = {"return_mae": 3.25, "return_bias": -2.5}
    new["iterations"]["2"]["return_error"] = {"return_mae": 1.5, "return_bias": 0.75}
    new["iterations"]["2"]["mm"] = {"accepted": False}
    half = _run(-10.0, -9.0, 1.0)
    half["iterations"]["2"]["return_error"] = {"return_mae": 1.0, "return_bias": 0.5}
    half["iterations"]["2"]["mm"] = {"accepted": True}
    for seed, result in enumerate([old, new, half]):
        path = tmp_path / "cartpole" / f"joint_seed{seed}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result))
    rows = [
        line.split(" | ")
        for line in report.joint_table(tmp_path, "", "### t")
        if line.startswith("| cartpole | ")
    ][1:]
    # columns 6, 7, 8: MAE it1 / it2, bias it1 / it2, the MM step
    assert [row[6:9] for row in rows] == [
        ["—", "—", "—"],
        ["3.25 / 1.50", "−2.50 / +0.75", "kept"],
        ["— / 1.00", "— / +0.50", "new"],
    ]


def test_the_seed_row_names_the_cpu_and_thread_time_and_marks_a_resumed_run(report):
    epyc, xeon = ({"cpu": name, "native_bf16": bf16} for name, bf16 in (("EPYC", 0), ("Xeon", 1)))
    run = _run(-20.0, -19.0, 1.0) | {"total_seconds": 6000.0, "total_cpu_seconds": 4800.0}
    run["phases"] = {"it1/vae": {"machine": epyc}, "it1/planning": {"machine": xeon}}
    row = report.seed_row("cartpole", 3, run)
    assert row.endswith("| 100.0 / 80.0 | EPYC (no native bf16); Xeon (native bf16) | — |")
    run["phases"]["it1/planning"]["resumed_at"] = [40000]
    assert "| 100.0 / 80.0 (resumed) |" in report.seed_row("cartpole", 3, run)
    older = _run(-20.0, -19.0, 1.0)  # before phases recorded their machine and thread time
    assert report.seed_row("cartpole", 3, older).endswith("| 10.0 / — | — | — |")


def test_a_run_that_returned_the_two_stage_policy_is_a_tie_whatever_its_stderr(report, tmp_path):
    results = tmp_path / "res"
    same = _run(-10.15, -10.11, 0.04, stderr=0.01)  # beyond 2 s.e., but the same policy
    same["iterations"]["2"].update(mm={"accepted": True}, objective={"kept": {"transitions": 0}})
    rejected = _run(-10.0, -9.0, 1.0, stderr=0.1)
    rejected["iterations"]["2"]["mm"] = {"accepted": False}
    new = _run(-10.0, -9.0, 1.0, stderr=0.1)
    new["iterations"]["2"].update(mm={"accepted": True}, objective={"kept": {"transitions": 5}})
    for seed, result in enumerate([same, rejected, new]):
        path = results / "pendulum" / f"joint_seed{seed}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result))
    lines = report.joint_table(results, "", "### t")
    assert "| 1 / 2 / 0 |" in next(line for line in lines if line.startswith("| pendulum | 3 |"))
    per_seed = lines[lines.index("Per seed:") :]
    verdicts = [line.split(" | ")[5] for line in per_seed if line.startswith("| pendulum | ")]
    assert verdicts == ["tie (same policy)", "tie (same policy)", "joint better"]


def _with_return_error(result: dict, real: list[float], predicted: list[float]) -> dict:
    error = {"real_return": real, "predicted_return": predicted}
    result["iterations"]["1"]["return_error"] = error
    return result


def test_the_two_stage_model_error_figure_has_a_panel_per_study_with_the_record(report, tmp_path):
    results, figures = tmp_path / "res", tmp_path / "figures"
    shifted = _with_return_error(_run(-70.0, -60.0, 10.0), [-70.0, -75.0], [-60.0, -74.0])
    for study, seed, result in (
        ("default", 0, _with_return_error(_run(-10.0, -9.0, 1.0), [-10.0, -11.0], [-10.5, -11.0])),
        ("default", 1, _run(-10.0, -9.0, 1.0)),  # recorded before the model error was
        ("shift_x", 2, shifted),
        ("paper", 0, _run(-50.0, -12.0, 38.0)),  # no record: no panel
    ):
        (results / study / "pendulum").mkdir(parents=True, exist_ok=True)
        path = results / study / "pendulum" / f"joint_seed{seed}.json"
        path.write_text(json.dumps(result))
    panels = [
        report.return_error_panel(
            s, "pendulum", report.recorded_runs(results / s, "pendulum", "joint")
        )
        for s in ("default", "paper", "shift_x")
    ]
    assert panels[1] is None
    (default_title, default_series), (shift_title, shift_series) = panels[0], panels[2]
    assert list(default_series) == ["seed 0"] and list(shift_series) == ["seed 2"]
    assert default_title.startswith("preset=default, pendulum: MAE 0.25")
    assert "0 of 2 over-predicted" in default_title
    assert "MAE 5.50" in shift_title and "1 of 2 over-predicted" in shift_title
    lines = report.return_error_figure(results, figures)
    assert (figures / report.RETURN_ERROR_FIGURE).stat().st_size > 0
    assert len(lines) == 1 and report.RETURN_ERROR_FIGURE in lines[0]
    assert report.return_error_figure(tmp_path / "empty", tmp_path / "none") == []
    assert not (tmp_path / "none").exists()


def test_runs_in_several_folders_are_reported_together(report, tmp_path):
    first, second = tmp_path / "a" / "runs", tmp_path / "b" / "runs"
    results, doc, figures = tmp_path / "res", tmp_path / "r.md", tmp_path / "figures"
    for runs, seed in ((first, 1), (second, 0)):
        run_dir = runs / "joint" / "paper" / "pendulum" / f"seed{seed}"
        _write(run_dir, _run(-78.0, -12.0 - seed, 66.0))
        (run_dir / "figures").mkdir()
        (run_dir / "figures" / "it2_evaluation_trajectories.png").write_bytes(f"{seed}".encode())
    report.main(
        ["--runs", str(first), str(second), "--results", str(results), "--docs", str(doc.parent)]
    )
    assert {p.name for p in (results / "paper" / "pendulum").iterdir()} == {
        "joint_seed0.json",
        "joint_seed1.json",
    }
    assert "| pendulum | 2 |" in "\n".join(
        _section(_pages(doc.parent), "### Table 1, preset=paper")
    )
    # the figure comes from the lowest finished seed over both folders, whichever is first
    (figures / "fig7_joint_trajectories_paper.png").unlink(missing_ok=True)
    report.copy_figures([first, second], figures)
    assert (figures / "fig7_joint_trajectories_paper.png").read_bytes() == b"0"
    with pytest.raises(SystemExit, match="nope"):
        report.main(["--runs", str(first), str(tmp_path / "nope")])


def test_runs_of_more_than_two_iterations_get_a_row_per_iteration(report, tmp_path):
    results = tmp_path / "res"
    run = _run(-70.0, -50.0, 20.0, random=-80.0)
    run["iterations"] = {
        k: {"eval": {"mean": mean}, "kappa": 1e-4} for k, mean in (("1", -70.0), ("2", -50.0))
    }
    run["iterations"]["2"]["paired_difference"] = {"mean": 20.0, "stderr": 1.0}
    steps = {"model_step": -2.0, "policy_step": 22.0, "iteration_step": 20.0, "accepted": True}
    run["iterations"]["2"]["mm"] = steps
    run["iterations"]["3"] = {"mm": {**steps, "iteration_step": -1.0, "accepted": False}}
    run["iterations"]["3"]["eval"] = {"mean": -50.0}
    run["iterations"]["3"]["paired_difference"] = {"mean": 20.0, "stderr": 1.0}
    run["stopped"] = {"after_iteration": 3, "planned_iterations": 5}
    run["phases"] = {"it3/planning": {"seconds": 600.0}, "it3/evaluation": {"seconds": 60.0}}
    two_iterations = _run(-70.0, -60.0, 10.0)  # a K = 2 run: no rows of its own
    for seed, result in enumerate([run, two_iterations]):
        path = results / "shift_x" / "cartpole" / f"joint_seed{seed}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result))
    (results / "oracle" / "cartpole").mkdir(parents=True)
    (results / "oracle" / "cartpole" / "bounds_seed0.json").write_text(
        json.dumps({"oracle": {"mean": -20.0}})
    )
    lines = report.joint_table(results, "shift_x", "### t", tasks=("cartpole",))
    rows = lines[lines.index("Per outer iteration (runs with `joint.outer_iterations` > 2):") :]
    cells = [line.split(" | ") for line in rows if line.startswith("| cartpole | ")]
    assert [c[2] for c in cells] == ["1", "2", "3", "stop"]  # seed 1 (K = 2) has no rows
    # iteration 3 kept the previous agent: the same return, gap (−50 + 80) / 60 = 0.50
    assert cells[2][3:9] == [
        "−50.00",
        "+20.00 ± 1.00",
        "0.50",
        "−2.00 + 22.00 = −1.00: kept",
        "—",
        "11.0 |",
    ]
    assert "after iteration 3 of 5" in cells[3][3]


def test_the_tables_are_computed_from_the_per_task_returns(report, tmp_path):
    run = _run(-50.0, -40.0, 10.0)  # stored summaries that the per-task arrays contradict
    run["iterations"]["1"]["eval"] = {"per_task": [-10.0, -12.0], "mean": -50.0}
    run["iterations"]["2"]["eval"] = {"per_task": [-9.0, -9.0], "mean": -40.0}
    path = tmp_path / "pendulum" / "joint_seed0.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(run))
    row = report.seed_row("pendulum", 0, run)
    # two-stage −11, joint −9, paired +2 ± 1 (task by task: +1, +3)
    assert row.startswith("| pendulum | 0 | −11.00 | −9.00 | +2.00 ± 1.00 | tie |")
    summary = next(
        line
        for line in report.joint_table(tmp_path, "", "### t", tasks=("pendulum",))
        if line.startswith("| pendulum | 1 |")
    )
    assert "| −11.00 | **−9.00** | +2.00 |" in summary


def _joint_run(two_stage, joint, random):
    return {
        "joint_return": sum(joint) / len(joint),
        "joint_iteration": 2,
        "bounds": {"random": {"mean": sum(random) / len(random), "per_task": random}},
        "iterations": {
            "1": {"kappa": 1e-4, "eval": {"per_task": two_stage}},
            "2": {"kappa": 2e-4, "eval": {"per_task": joint}},
        },
        "total_seconds": 1800.0,
    }


def _peer(per_task, random, seconds=240.0, steps=20_000):
    return {
        "last": {"per_task": per_task, "step": steps},
        "random": {"per_task": random},
        "train_seconds": seconds,
        "provenance": {"config": {"peer": {"gradient_steps": steps}}},
    }


def test_peers_are_collected_beside_their_run_and_paired_with_joint(report, tmp_path):
    runs, random = tmp_path / "runs", [-20.0, -22.0, -24.0]
    for seed, joint in ((0, [10.0, 12.0, 14.0]), (1, [0.0, 3.0, 0.0])):
        run = runs / "joint" / "halfcheetah" / f"seed{seed}"
        _write(run, _joint_run([0.0, 0.0, 0.0], joint, random))
        peer = _peer([30.0, 32.0, 34.0] if seed == 0 else [0.0, 0.0, 0.0], random)
        _write(run / "peers" / "td3bc-none", peer)
    # a peer evaluated on other tasks (another random baseline) is listed but not paired
    _write(
        runs / "joint" / "halfcheetah" / "seed1" / "peers" / "iql-belief",
        _peer([5.0] * 3, [0.0] * 3),
    )
    doc = tmp_path / "results.md"
    report.main(
        ["--runs", str(runs), "--results", str(tmp_path / "res"), "--docs", str(doc.parent)]
    )
    assert (tmp_path / "res" / "default" / "halfcheetah" / "peer-td3bc-none_seed1.json").is_file()
    lines = _pages(doc.parent).splitlines()
    row = next(line for line in lines if line.startswith("| `td3bc-none` | 2 |"))
    # returns 32 and 0: 16 ± 16; joint − peer: seed 0 −20 (worse), seed 1 +1 ± 1 (tie)
    assert (
        "| 16.00 ± 16.00 | −9.50 ± 10.50 | 0 / 1 / 1 |" in row and "| 4.0 | 20,000 steps |" in row
    )
    seed0 = next(line for line in lines if line.startswith("| 0 | −22.00 |"))
    assert "32.00 (−20.00 ± 0.00, joint worse)" in seed0
    unpaired = next(line for line in lines if line.startswith("| `iql-belief` | 1 |"))
    assert "| 5.00 | — | 0 / 0 / 0 |" in unpaired


def test_the_readme_table_is_generated_between_its_markers(report, tmp_path):
    runs, random = tmp_path / "runs", [-20.0, -22.0, -24.0]
    for seed, joint in ((0, [10.0, 12.0, 14.0]), (1, [0.0, 3.0, 0.0])):
        run = runs / "joint" / "halfcheetah" / f"seed{seed}"
        _write(run, _joint_run([0.0, 0.0, 0.0], joint, random))
        _write(run / "peers" / "iql-none", _peer([30.0, 32.0, 34.0], random))
    readme = tmp_path / "README.md"
    readme.write_text(
        "# x\n\nabove\n\n<!-- results:begin -->\nold\n<!-- results:end -->\n\nbelow\n"
    )
    report.main(
        [
            "--runs",
            str(runs),
            "--results",
            str(tmp_path / "res"),
            "--doc",
            str(tmp_path / "r.md"),
            "--readme",
            str(readme),
        ]
    )
    text = readme.read_text()
    assert "above" in text and "below" in text and "\nold\n" not in text
    row = next(line for line in text.splitlines() if "| halfcheetah | 2 |" in line)
    # random −22, two-stage 0, joint 12 and 1 (6.5 ± 5.5): seed 0 better, seed 1 +1 ± 1 a tie
    assert "| −22.00 | 0.00 ± 0.00 | 6.50 ± 5.50 | 1 / 1 / 0 | 32.00 (`iql-none`) | — |" in row
    assert len([line for line in text.splitlines() if line.startswith("| [")]) == 1


# --- the committed results pages against results/ -------------------------------------------

DOCS = REPO / "docs"
_BLOCK_RE = re.compile(r"<!-- generated:begin (\S+) -->\n(.*?)<!-- generated:end \1 -->", re.DOTALL)


@pytest.fixture(scope="module")
def regenerated(report, tmp_path_factory):
    """The results pages, the README and the plots as recipes/report.py writes them from the
    committed results/ (no runs folder), into a copy of docs/."""
    tmp = tmp_path_factory.mktemp("regenerated")
    shutil.copytree(DOCS, tmp / "docs", ignore=shutil.ignore_patterns("reference", "tutorials"))
    shutil.copy(REPO / "README.md", tmp / "README.md")
    (tmp / "runs").mkdir()
    before = sorted(p.relative_to(REPO) for p in (REPO / "results").rglob("*"))
    report.main(
        [
            "--runs",
            str(tmp / "runs"),
            "--results",
            str(REPO / "results"),
            "--docs",
            str(tmp / "docs"),
            "--readme",
            str(tmp / "README.md"),
        ]
    )
    assert sorted(p.relative_to(REPO) for p in (REPO / "results").rglob("*")) == before
    return tmp


def _current_pages(report) -> list[Path]:
    return [DOCS / name for name in report.PAGES if name != "results/archive.md"]


def test_every_results_page_is_what_the_report_writes_from_results(report, regenerated):
    for name in report.PAGES:
        assert (regenerated / "docs" / name).read_text() == (DOCS / name).read_text(), name
    assert (regenerated / "README.md").read_text() == (REPO / "README.md").read_text()
    for figure in ("gap_closed.png", "planning_curves.png", report.RETURN_ERROR_FIGURE):
        fresh = (regenerated / "docs" / "figures" / figure).read_bytes()
        assert fresh == (DOCS / "figures" / figure).read_bytes(), figure


def _table_rows(text: str, first_column: str) -> list[list[str]]:
    """The cells of the table whose header starts with ``| <first_column> |``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"| {first_column} |"))
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def test_the_mujoco_table_s_numbers_and_the_oracle_each_gap_uses(report):
    """The HalfCheetah rows of preset=default, recomputed from results/: the returns, the
    paired difference, and each gap against the seed's own oracle where it has one."""
    from reporting.numbers import fmt, joint_return, paired, two_stage_return

    results = REPO / "results"
    page = (DOCS / "results" / "halfcheetah.md").read_text()
    rows = [r for r in _table_rows(page, "run") if r[0] == "`preset=default`"]
    runs = dict(report.recorded_runs(results / "default", "halfcheetah", "joint"))
    oracles = {
        s: b["oracle"]["mean"]
        for s, b in report.recorded_runs(results / "oracle", "halfcheetah", "bounds")
    }
    assert rows and len(rows) <= len(runs) and oracles
    mean_oracle = sum(oracles.values()) / len(oracles)
    uses = set()
    for row in rows:
        seed = int(row[1])
        r = runs[seed]
        assert row[2] == fmt(two_stage_return(r), signed=True)
        assert row[3] == fmt(joint_return(r), signed=True)
        assert row[4].startswith(fmt(*paired(r), signed=True))
        top = oracles.get(seed, mean_oracle)
        random_ = r["bounds"]["random"]["mean"]
        gaps = [
            fmt((v - random_) / (top - random_)) for v in (two_stage_return(r), joint_return(r))
        ]
        assert row[5] == " / ".join(gaps)
        which = f"seed {seed}'s" if seed in oracles else f"mean of {len(oracles)}"
        assert row[6] == f"{fmt(top)} ({which})"
        uses.add(seed in oracles)
    assert uses == {True, False}  # both kinds of oracle are in the table
    summary = _table_rows(page, "task")[0]
    assert summary[4] == f"**{fmt(*report.mean_se([joint_return(r) for r in runs.values()]))}**"


_SUM = re.compile(r"(−?\d+\.\d\d) \+ (−?\d+\.\d\d) = (−?\d+\.\d\d)")


def test_the_mm_step_s_model_and_policy_halves_sum_to_the_iteration(report):
    found = 0
    for page in [*_current_pages(report), DOCS / "results" / "archive.md"]:
        for model, policy, whole in _SUM.findall(page.read_text()):
            a, b, c = (float(v.replace("−", "-")) for v in (model, policy, whole))
            assert abs(a + b - c) <= 0.015, (page.name, model, policy, whole)
            found += 1
    assert found > 10
    # and each MM-page row's halves are the recorded ones
    mm = (DOCS / "results" / "mm-test.md").read_text()
    rows = _table_rows(mm, "study")
    assert rows
    for study, task, seed, k, *_, cell in rows:
        runs = dict(report.recorded_runs(REPO / "results" / study.strip("`"), task, "joint"))
        assert cell == report.mm_cell(runs[int(seed)]["iterations"][k])


_WORDS = re.compile(r"\b(superseded|issue|session)\b", re.IGNORECASE)


def test_no_page_outside_the_archive_speaks_of_superseded_runs_issues_or_sessions():
    pages = [p for p in DOCS.rglob("*.md") if p != DOCS / "results" / "archive.md"]
    assert len(pages) > 10
    hits = [
        f"{p.relative_to(DOCS)}:{n}: {line.strip()}"
        for p in pages
        for n, line in enumerate(p.read_text().splitlines(), 1)
        if _WORDS.search(line)
    ]
    assert hits == []


def _prose(text: str) -> str:
    """A page without its generated blocks, code blocks, indented commands and table rows."""
    text = _BLOCK_RE.sub("", text)
    text = re.sub(r"^```.*?^```", "", text, flags=re.MULTILINE | re.DOTALL)
    return "\n".join(line for line in text.splitlines() if not line.startswith(("    ", "|")))


_FIGURE = re.compile(r"[+−-]?\d+\.\d+")
_HASH = re.compile(r"\b(?=[0-9a-f]*\d)(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}\b")


def test_prose_quotes_only_figures_of_the_generated_tables_beside_it(report):
    """A decimal figure in a current page's prose is one its own generated blocks print, and
    no commit hash is outside a provenance column."""
    for page in _current_pages(report):
        text = page.read_text()
        blocks = "\n".join(m.group(2) for m in _BLOCK_RE.finditer(text))
        assert blocks, page.name
        prose = _prose(text)
        quoted = [f for f in _FIGURE.findall(prose) if f.lstrip("+−-") not in blocks]
        assert quoted == [], page.name
        assert _HASH.findall(prose) == [], page.name


def test_every_figure_is_committed_and_shown_by_a_page():
    texts = "\n".join(p.read_text() for p in DOCS.rglob("*.md"))
    figures = sorted((DOCS / "figures").rglob("*.png"))
    assert figures
    unshown = [
        str(f.relative_to(DOCS))
        for f in figures
        if f"figures/{f.relative_to(DOCS / 'figures').as_posix()}" not in texts
    ]
    assert unshown == []
    for page in DOCS.rglob("*.md"):
        for link in re.findall(r"\]\(((?:\.\./)?figures/[^)]+\.png)\)", page.read_text()):
            assert (page.parent / link).resolve().is_file(), (page.name, link)


def test_the_results_layout_is_study_then_task_with_one_archive():
    results = REPO / "results"
    tasks = {"pendulum", "cartpole", "halfcheetah"}
    for study in (p for p in results.iterdir() if p.is_dir()):
        children = {p.name for p in study.iterdir() if p.is_dir()}
        if study.name == "archive":
            for old in study.iterdir():
                assert old.is_dir() and (old / "README.md").is_file(), old
                assert {p.name for p in old.iterdir() if p.is_dir()} <= tasks, old
            continue
        assert study.name not in tasks and children and children <= tasks, study
        assert not [p for p in study.iterdir() if p.is_file()], study


def _aware_run(two: list[float], joint: list[float], objective: float) -> dict:
    def it(per_task, mm=None):
        n = len(per_task)
        mean = sum(per_task) / n
        record = {
            "eval": {"mean": mean, "stderr": 0.5, "per_task": per_task},
            "objective": {"kept": {"mean": objective, "stderr": 0.5}},
        }
        return record if mm is None else {**record, "mm": mm}

    mm = {"model_step": 1.0, "policy_step": 2.0, "iteration_step": 3.0, "accepted": True}
    return {
        "bounds": {"random": {"mean": -20.0, "per_task": [-20.0] * len(two)}},
        "iterations": {"1": it(two), "2": it(joint, mm)},
        "joint_iteration": 2,
        "phases": {},
    }


def test_the_aware_table_pairs_joint_with_the_seeds_best_peer_and_marks_the_bound(report, tmp_path):
    from reporting.aware_tables import aware_table

    results = tmp_path / "results"
    (results / "default" / "halfcheetah").mkdir(parents=True)
    (results / "aware_x" / "halfcheetah").mkdir(parents=True)
    default = _aware_run([0.0, 2.0], [1.0, 3.0], objective=100.0)  # J far above real: ✗
    aware = _aware_run([0.0, 2.0], [10.0, 14.0], objective=12.0)  # J ≤ real + 2 s.e.: ✓
    (results / "default" / "halfcheetah" / "joint_seed0.json").write_text(json.dumps(default))
    (results / "aware_x" / "halfcheetah" / "joint_seed0.json").write_text(json.dumps(aware))
    for name, per_task in (("td3bc-none", [5.0, 7.0]), ("bc-none", [8.0, 9.0])):
        peer = {"last": {"per_task": per_task}}
        path = results / "default" / "halfcheetah" / f"peer-{name}_seed0.json"
        path.write_text(json.dumps(peer))
    lines = aware_table(results, "halfcheetah")
    assert len(lines) == 4  # header, rule, the default run, the aware run
    default_row, aware_row = lines[2], lines[3]
    assert "`bc-none`" in aware_row  # mean 8.5 beats TD3+BC's 6.0
    assert "+3.50 ± 1.50 (joint better)" in aware_row  # differences 2 and 5, task by task
    assert "100.00 / 1.00 ✗; 100.00 / 2.00 ✗" in default_row
    assert "12.00 / 1.00 ✗; 12.00 / 12.00 ✓" in aware_row


def _scaling_point(axis: str, value: int, seconds: float, mem_mb: float) -> dict:
    sizes = {"B": 256, "z": 1} if axis == "z_dim" else {"N": 50, "z": 1}
    sizes[{"z_dim": "z"}.get(axis, axis)] = value
    units = sizes["B"] if axis == "z_dim" else value * sizes["N"]
    return {
        "piece": "belief" if axis == "z_dim" else "elbo",
        "variant": "grid" if axis == "z_dim" else "",
        "axis": axis,
        "value": value,
        "sizes": sizes,
        "seconds": seconds,
        "us_per_unit": 1e6 * seconds / units,
        "unit": "env" if axis == "z_dim" else "transition",
        "mem_mb": mem_mb,
    }


def test_the_scaling_table_is_written_from_the_study_s_json(report, tmp_path):
    """One row per fit of ``results/scaling/<task>/scaling.json``, on the model-studies page:
    the axis' range, the slopes over sizes (per added dimension for ``z_dim``), the memory."""
    from reporting.model_study_tables import SCALING

    m_points = [_scaling_point("M", m, 1e-5 * m, 0.01 * m) for m in (10, 100, 1000)]
    z_times = (0.001, 0.004, 0.02)
    z_points = [_scaling_point("z_dim", d, t, 10.0 * d) for d, t in enumerate(z_times, 1)]
    fits = [
        {"piece": "elbo", "variant": "", "axis": "M", "time_slope": 1.0, "time_slope_upper": 0.9},
        {"piece": "belief", "variant": "grid", "axis": "z_dim"}
        | {"time_slope": 2.0, "time_slope_upper": 2.5},
    ]
    results, docs = tmp_path / "results", tmp_path / "docs"
    (results / SCALING).parent.mkdir(parents=True)
    (results / SCALING).write_text(json.dumps({"points": m_points + z_points, "fits": fits}))
    (tmp_path / "runs").mkdir()
    report.main(["--runs", str(tmp_path / "runs"), "--results", str(results), "--docs", str(docs)])
    page = (docs / "results" / "model-studies.md").read_text()
    rows = _table_rows(page, "piece")
    assert [r[0] for r in rows] == ["ELBO step", "grid belief"]
    m_row, z_row = rows
    first, last = m_points[0], m_points[-1]
    assert m_row[2] == f"{first['value']:,} → {last['value']:,}"
    assert m_row[5] == f"{fits[0]['time_slope']:.2f} / {fits[0]['time_slope_upper']:.2f}"
    assert m_row[6].startswith(f"{last['mem_mb']:.0f} MB (≈ ")
    per_dim = [b / a for a, b in itertools.pairwise(z_times)]
    assert z_row[5] == " and ".join(f"×{f:.1f}" for f in per_dim) + " per dim"
    assert z_row[1].startswith(f"z_dim (B = {z_points[0]['sizes']['B']}")
    assert f"`{Path('results', SCALING).as_posix()}`" in page
