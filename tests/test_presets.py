"""The presets: every line of preset=paper names its row of docs/deviations.md, and the
recipe prints and validates each preset."""

import dataclasses
import re
import subprocess
import sys

import yaml
from hydra import compose, initialize_config_dir

from conftest import REPO
from iwvi.config.hydra import to_run_config

PRESETS = REPO / "recipes" / "config" / "preset"


def leaves(tree: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out |= leaves(value, f"{prefix}{key}.")
        else:
            out[f"{prefix}{key}"] = value
    return out


def test_every_paper_preset_line_names_an_existing_row_of_the_deviations_table():
    text = (PRESETS / "paper.yaml").read_text()
    deviations = (REPO / "docs" / "deviations.md").read_text()
    rows = set(re.findall(r"^\| ([^|]+?) \|", deviations, flags=re.M))
    settings = [line for line in text.splitlines() if re.match(r"\s+\w+: \S", line)]
    assert settings
    for line in settings:
        row = re.search(r'# row "([^"]+)"', line)
        assert row, f"paper.yaml: {line.strip()!r} names no row of docs/deviations.md"
        assert row.group(1) in rows, f"docs/deviations.md has no row {row.group(1)!r}"


def test_each_preset_composes_to_a_valid_config_and_paper_differs_only_where_listed():
    with initialize_config_dir(config_dir=str(REPO / "recipes" / "config"), version_base="1.3"):
        default = to_run_config(compose("joint_opt"))
        paper = to_run_config(compose("joint_opt", overrides=["preset=paper"]))
    assert (default.preset, paper.preset) == ("default", "paper")
    listed = leaves(yaml.safe_load((PRESETS / "paper.yaml").read_text()))
    for dotted, value in listed.items():
        obj = paper
        for part in dotted.split("."):
            obj = getattr(obj, part)
        assert obj == value or dotted == "run_dir", dotted
    assert paper.run_dir == "runs/joint/paper/pendulum/seed0"
    assert default.sac.check_every and not paper.sac.check_every


def test_the_recipe_prints_the_paper_preset():
    out = subprocess.run(
        [sys.executable, str(REPO / "recipes" / "joint_opt.py"), "preset=paper", "--cfg", "job"],
        capture_output=True,
        text=True,
        check=True,
    )
    job = yaml.safe_load(out.stdout)
    assert job["preset"] == "paper" and job["joint"]["final_ratio_refit"] is True
    assert job["sac"]["warm_start"] == "warm_optimizer" and job["model"]["angle_features"] is False


SHIFTS = sorted(p.stem for p in (REPO / "recipes" / "config" / "shift").glob("*.yaml"))


def test_each_shift_regime_shapes_only_the_data_of_its_own_task():
    import math

    from iwvi.config import task_family

    assert SHIFTS  # the covariate-shift study has its regimes
    with initialize_config_dir(config_dir=str(REPO / "recipes" / "config"), version_base="1.3"):
        plain = to_run_config(compose("joint_opt"))
        for regime in SHIFTS:
            task = regime.split("_")[0]
            config = to_run_config(
                compose("joint_opt", overrides=[f"shift={regime}", f"task={task}"])
            )
            assert config.run_dir == f"runs/joint/shift_{regime}/{task}/seed0"
            family = task_family(config)
            low = dict(zip(family.state_names, config.data.initial_low, strict=True))
            assert abs(low["angle"] - 0.9 * math.pi) < 1e-5  # every regime starts hanging down
            unshifted = to_run_config(compose("joint_opt", overrides=[f"task={task}"]))
            differ = {
                f.name
                for f in dataclasses.fields(config)
                if getattr(config, f.name) != getattr(unshifted, f.name)
            }
            assert differ == {"data", "run_dir"}, differ
        assert plain.data.initial_low is None


def test_each_shift_regime_makes_the_upright_states_rare_but_not_absent():
    sys.modules.pop("shift_coverage", None)
    import shift_coverage

    with initialize_config_dir(config_dir=str(REPO / "recipes" / "config"), version_base="1.3"):
        for regime in SHIFTS:
            task = regime.split("_")[0]
            plain = shift_coverage.coverage(to_run_config(compose("joint_opt", [f"task={task}"])))
            shifted = shift_coverage.coverage(
                to_run_config(compose("joint_opt", [f"task={task}", f"shift={regime}"]))
            )
            assert 0 < shifted[0] < plain[0] / 4, (regime, shifted, plain)
            assert 0 < shifted[1] < plain[1], (regime, shifted, plain)
