"""Users' task families: parameter laws, families by import path and entry point, the main job
on a family written outside the package, and what its wandb run holds."""

from __future__ import annotations

import json
import os
import re
import struct
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from conftest import REPO, page_command, page_files
from iwvi.config import RunConfig, task_family
from iwvi.tasks import (
    CartpoleSwingUp,
    DiscreteChoice,
    IndependentLaws,
    LogUniform,
    ParamLaw,
    RandomSign,
    TaskFamily,
    TaskFamilyEnv,
    UniformBox,
    UnknownFamilyError,
    ViscousPendulum,
    available_families,
    make_family,
)
from iwvi.utils import SafeLogger, make_logger

PAGE = REPO / "docs" / "tutorials" / "main-job.md"


# -- parameter laws ----------------------------------------------------------------------------
def test_builtin_families_draw_the_same_parameters_as_a_plain_uniform_box():
    for family, low, high in (
        (ViscousPendulum(), [0.0], [0.3]),
        (CartpoleSwingUp(), [0.05, 0.4], [0.3, 0.5]),
    ):
        got = family.sample_params((64,), torch.Generator().manual_seed(3))
        u = torch.rand((64, len(low)), generator=torch.Generator().manual_seed(3))
        expected = torch.tensor(low) + (torch.tensor(high) - torch.tensor(low)) * u
        assert torch.equal(got, expected)
        assert isinstance(family.params, UniformBox)


LAWS = {
    "box": UniformBox([0.0, -1.0], [0.3, 1.0], names=["a", "b"]),
    "log_uniform": LogUniform([0.01], [1.0], names=["friction"]),
    "discrete": DiscreteChoice([[0.5, 1.0], [2.0, 3.0]], probs=[0.2, 0.8], names=["m", "l"]),
    "random_sign": RandomSign(UniformBox([0.3], [0.8], names=["wind"])),
    "independent": IndependentLaws(
        LogUniform([0.05], [5.0], names=["friction"]),
        RandomSign(UniformBox([0.3, 1.0], [0.8, 2.0], names=["wind", "mass"]), dims=[0]),
    ),
}


@pytest.mark.parametrize("law", LAWS.values(), ids=LAWS.keys())
def test_laws_sample_inside_their_support_and_fill_their_bounds(law):
    x = law.sample((20_000,), torch.Generator().manual_seed(0))
    assert x.shape == (20_000, law.dim) and x.dtype == torch.float32
    assert law.contains(x).all()
    assert (x.min(0).values - law.low).abs().max() < 0.02 * (law.high - law.low).max() + 1e-6
    assert (law.high - x.max(0).values).abs().max() < 0.02 * (law.high - law.low).max() + 1e-6
    again = law.sample((20_000,), torch.Generator().manual_seed(0))
    assert torch.equal(x, again)  # the same seed, the same tasks
    assert all(name in repr(law) for name in law.names)
    assert isinstance(law, ParamLaw)


def test_each_law_has_its_own_shape():
    gen = torch.Generator().manual_seed(1)
    friction = LAWS["log_uniform"].sample((40_000,), gen)[:, 0]
    decades = torch.histc(friction.log10(), bins=2, min=-2.0, max=0.0)
    assert (decades / 40_000 - 0.5).abs().max() < 0.01  # each decade equally likely

    wind = LAWS["random_sign"].sample((40_000,), gen)[:, 0]
    assert (wind.abs() >= 0.3).all() and abs(float((wind > 0).float().mean()) - 0.5) < 0.01
    assert LAWS["random_sign"].contains(torch.tensor([[-0.5], [0.5], [0.0], [0.9]])).tolist() == [
        True,
        True,
        False,
        False,
    ]
    assert repr(LAWS["random_sign"]) == "RandomSign(UniformBox(wind=[0.3, 0.8]))"

    discrete = LAWS["discrete"]
    x = discrete.sample((40_000,), gen)
    assert abs(float((x[:, 0] == 2.0).float().mean()) - 0.8) < 0.01
    assert discrete.contains(torch.tensor([[2.0, 3.0], [0.5, 3.0]])).tolist() == [True, False]

    mixed = LAWS["independent"].sample((40_000,), gen)
    assert (mixed[:, 1] < 0).any() and (mixed[:, 2] > 0).all()  # only dim 0 of the box is signed


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: LogUniform([0.0], [1.0], names=["c"]), "low of 'c' is 0.0; expected > 0"),
        (lambda: UniformBox([1.0], [0.0], names=["c"]), "expected low <= high"),
        (lambda: DiscreteChoice([1.0, 2.0], probs=[1.0]), "expected 2 non-negative weights"),
        (
            lambda: RandomSign(UniformBox([-1.0], [1.0], names=["w"])),
            "expected a law on values >= 0",
        ),
        (lambda: UniformBox([0.0], [1.0], names=["a", "b"]), "2 names for 1 dimension(s)"),
    ],
)
def test_bad_laws_are_refused_with_the_reason(build, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        build()


class Masses(TaskFamily):
    """A mass on a frictionless track, its mass one of three values."""

    name = "masses"
    state_names = ("position", "velocity")
    action_names = ("force",)
    param_names = ("mass",)
    horizon = 20

    def __init__(self, masses=(0.5, 1.0, 2.0)):
        super().__init__([-1.0], [1.0], DiscreteChoice(list(masses), names=self.param_names))

    def sample_initial_state(self, batch_shape, generator=None, device=None):
        return torch.zeros((*batch_shape, 2), device=device)

    def dynamics(self, state, action, params):
        v = state[..., 1] + 0.1 * action[..., 0] / params[..., 0]
        return torch.stack((state[..., 0] + 0.1 * v, v), dim=-1)

    def reward(self, state, action):
        return -state[..., 0].abs()


def test_a_family_with_a_discrete_law_needs_no_sample_params_override():
    family = Masses()
    assert repr(family) == "Masses(params=DiscreteChoice(mass in {0.5, 1, 2}), horizon=20)"
    params = family.sample_params((500,), torch.Generator().manual_seed(0))
    assert set(params.flatten().tolist()) == {0.5, 1.0, 2.0}
    env = TaskFamilyEnv(family, batch_size=[3])
    env.set_seed(0)
    check_env_specs(env)
    with pytest.raises(TypeError, match="expected a ParamLaw"):
        TaskFamily.__init__(family, [-1.0], [1.0], params=(0.0, 1.0))
    with pytest.raises(ValueError, match="parameter law has 2 dims, expected 1"):
        TaskFamily.__init__(family, [-1.0], [1.0], UniformBox([0, 0], [1, 1]))


# -- finding a user's family -------------------------------------------------------------------
FAMILY_MODULE = """
import torch
from iwvi.tasks import LogUniform, TaskFamily


class Drifter(TaskFamily):
    name = "drifter"
    state_names = ("x",)
    action_names = ("u",)
    param_names = ("drift",)
    horizon = 10

    def __init__(self, drift_range=(0.1, 1.0)):
        super().__init__([-1.0], [1.0], LogUniform([drift_range[0]], [drift_range[1]], ["drift"]))

    def sample_initial_state(self, batch_shape, generator=None, device=None):
        return torch.zeros((*batch_shape, 1), device=device)

    def dynamics(self, state, action, params):
        return state + 0.1 * (action + params)

    def reward(self, state, action):
        return -state[..., 0].abs()
"""


def test_a_family_in_the_working_directory_resolves_by_import_path(tmp_path, monkeypatch):
    module = "user_drifter_cwd"
    (tmp_path / f"{module}.py").write_text(FAMILY_MODULE)
    monkeypatch.chdir(tmp_path)
    path_before = list(sys.path)
    try:
        family = make_family(f"{module}:Drifter", drift_range=(0.2, 0.4))
        assert family.name == "drifter" and repr(family.params) == "LogUniform(drift=[0.2, 0.4])"
        config = RunConfig(task="custom", family=f"{module}:Drifter")
        assert type(task_family(config)).__name__ == "Drifter"
        assert sys.path == path_before  # found without touching sys.path
    finally:
        sys.modules.pop(module, None)


def test_names_that_do_not_resolve_say_what_was_given_and_what_exists(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    registered = ["'cartpole'", "'pendulum'"]
    cases = {
        "no.such:Thing": ["family='no.such:Thing'", "no module 'no'", str(tmp_path), *registered],
        "iwvi.tasks:Pendulum": [
            "no attribute 'Pendulum'",
            "['CartpoleSwingUp', 'ViscousPendulum']",
        ],
        "iwvi.tasks:make_family": ["expected a subclass of iwvi.tasks.TaskFamily"],
        "iwvi.tasks:TaskFamily": ["is abstract", "dynamics"],
        "acrobot": ["task='acrobot' is unknown", "'module:Class'", *registered],
        "nocolon:": ["expected an import path 'module:Class'", *registered],
    }
    for name, fragments in cases.items():
        with pytest.raises(UnknownFamilyError) as err:
            make_family(name)
        for fragment in fragments:
            assert fragment in str(err.value), (name, fragment, str(err.value))
    for kwargs, message in (
        ({"task": "custom"}, "RunConfig: family=None; expected an import path module:Class"),
        ({"task": "custom", "family": "no.such:Thing"}, "RunConfig: family='no.such:Thing'"),
        (
            {"task": "pendulum", "family": "iwvi.tasks:CartpoleSwingUp"},
            "'pendulum' is the registered ViscousPendulum",
        ),
    ):
        with pytest.raises(ValueError, match=re.escape(message)):
            RunConfig(**kwargs)
    assert RunConfig(task="cartpole", family="iwvi.tasks:CartpoleSwingUp").family is not None


def test_an_installed_entry_point_is_a_family_name(tmp_path, monkeypatch):
    package = tmp_path / "user_entry_family"
    package.mkdir()
    (package / "__init__.py").write_text(FAMILY_MODULE)
    info = tmp_path / "user_entry_family-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: user-entry-family\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[iwvi.task_families]\nentry_drifter = user_entry_family:Drifter\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))  # as if pip-installed there
    try:
        assert "entry_drifter" in available_families()
        assert make_family("entry_drifter").name == "drifter"
        assert RunConfig(task="custom", family="entry_drifter").family == "entry_drifter"
        assert RunConfig(task="entry_drifter").task == "entry_drifter"
    finally:
        sys.modules.pop("user_entry_family", None)
    monkeypatch.undo()  # "uninstalled": the name goes, nothing was registered behind our back
    assert "entry_drifter" not in available_families()


# -- logger: summary scalars and the kept wandb run id -----------------------------------------
def test_summary_scalars_go_to_the_wandb_summary_and_resumes_keep_the_run_id(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "disabled")  # the environment's mode wins over mode=

    class Run:
        summary: dict

        def __init__(self):
            self.summary = {}

    class Fake:
        experiment = Run()

    logger = SafeLogger(Fake())
    logger.log_summary({"bounds/random": -80.0, "joint_return": -9.5})
    assert Fake.experiment.summary == {"bounds/random": -80.0, "joint_return": -9.5}

    first = make_logger("wandb", tmp_path, "x", mode="disabled")  # conftest: WANDB_MODE=disabled
    saved = (tmp_path / "wandb" / "run_id").read_text().strip()
    assert re.fullmatch(r"[a-z0-9]{8}", saved) and first.experiment.id == saved
    resumed = make_logger("wandb", tmp_path, "x", mode="disabled", resume=True)
    assert resumed.experiment.id == saved
    fresh = make_logger("wandb", tmp_path, "x", mode="disabled")
    assert fresh.experiment.id != saved
    assert (tmp_path / "wandb" / "run_id").read_text().strip() == fresh.experiment.id


def read_wandb_records(path: Path):
    """``(kind, {key: value})`` of every history and summary record of an offline ``.wandb``
    file, and ``("run", {"id": ...})`` (leveldb-log framing: 32 KiB blocks, 7-byte headers)."""
    from wandb.proto import wandb_internal_pb2 as pb

    raw, block, pos, pending = path.read_bytes(), 32768, 7, b""
    assert raw[:4] == b":W&B", f"{path} is not a wandb log"
    while pos + 7 <= len(raw):
        left = block - pos % block
        if left < 7:
            pos += left
            continue
        _, length, kind = struct.unpack("<IHB", raw[pos : pos + 7])
        data, pos = raw[pos + 7 : pos + 7 + length], pos + 7 + length
        if kind in (1, 2):
            pending = data
        elif kind in (3, 4):
            pending += data
        if kind not in (1, 4):
            continue
        record = pb.Record()
        record.ParseFromString(pending)
        which = record.WhichOneof("record_type")
        if which == "run":
            yield "run", {"id": record.run.run_id}
        elif which in ("history", "summary"):
            items = record.history.item if which == "history" else record.summary.update
            yield which, {i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in items}


def fault_injection_path() -> str:
    """PYTHONPATH with tests/ first, so ``hooks=[fault_injection:...]`` resolves."""
    return os.pathsep.join(filter(None, [str(REPO / "tests"), os.environ.get("PYTHONPATH")]))


@pytest.mark.slow
def test_a_family_in_a_file_of_ours_runs_through_the_main_job(tmp_path):
    files = page_files(PAGE)
    assert set(files) == {"puck.py", "make_puck_data.py"}
    for name, code in files.items():
        (tmp_path / name).write_text(code)
    # a wandb run of this test process leaves WANDB_* variables (its service) that would
    # capture the job's runs: the job starts from a clean wandb environment
    env = {k: v for k, v in os.environ.items() if not k.startswith("WANDB_")}
    env |= {"OMP_NUM_THREADS": "1", "WANDB_MODE": "offline", "WANDB_SILENT": "true"}
    run = lambda *cmd, **kw: subprocess.run(  # noqa: E731
        [sys.executable, *cmd], cwd=tmp_path, capture_output=True, text=True, **kw
    )
    made = run("make_puck_data.py", env=env)
    assert made.returncode == 0, made.stderr
    assert "RandomSign" in made.stdout and (tmp_path / "puck_data").is_dir()

    job = [str(REPO / "recipes" / "joint_opt.py"), *page_command(PAGE)]
    assert "task=custom" in job and "family=puck:WindyPuck" in job and "data.path=puck_data" in job
    kill = {"IWVI_KILL_AT": "post_planning:it2/planning", "PYTHONPATH": fault_injection_path()}
    killed = run(*job, "hooks=[fault_injection:register_kill_switch]", env={**env, **kill})
    assert killed.returncode != 0
    done = run(*job, env=env)
    assert done.returncode == 0, done.stderr[-3000:]

    run_dir = tmp_path / "runs" / "joint" / "custom" / "seed0"
    results = json.loads((run_dir / "results.json").read_text())
    assert {"two_stage_return", "joint_return", "paired_difference"} <= results.keys()
    assert "random" in results["bounds"]
    assert "family: puck:WindyPuck" in (run_dir / "run_config.yaml").read_text()
    assert not (run_dir / "offline_data").exists()  # the dataset came from data.path
    figures = {p.name for p in (run_dir / "figures").iterdir()}
    assert {"it1_vae_mu_vs_params.png", "it2_evaluation_trajectories.png"} <= figures
    assert {"it1_evaluation_return_error.png", "it2_evaluation_return_error.png"} <= figures

    run_id = (run_dir / "wandb" / "run_id").read_text().strip()
    logs = sorted((run_dir / "wandb").glob("offline-run-*/run-*.wandb"))
    assert len(logs) == 2 and all(p.name == f"run-{run_id}.wandb" for p in logs)
    history, summary, ids = set(), {}, set()
    for path in logs:
        for kind, values in read_wandb_records(path):
            if kind == "run":
                ids.add(values["id"])
            elif kind == "history":
                history |= values.keys()
            else:
                summary.update(values)
    assert ids == {run_id}  # the resumed job continued the same wandb run
    assert {"it1/vae/train_loss", "it1/eval/return", "it2/eval/return"} <= history
    # the planner's curves, one chart per planning phase, and its objective checks
    for it in ("it1", "it2"):
        assert {f"{it}/sac/loss_qvalue", f"{it}/sac/objective"} <= history
    assert {"bounds/random", "two_stage_return", "joint_return", "paired_difference"} <= set(
        summary
    )
    assert summary["joint_return"] == pytest.approx(results["joint_return"])
    assert summary["bounds/random"] == pytest.approx(results["bounds"]["random"]["mean"])


@pytest.mark.slow
def test_unresolvable_tasks_fail_at_once_from_the_command_line(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    job = [sys.executable, str(REPO / "recipes" / "joint_opt.py"), "logger.backend=none"]
    for overrides, fragments in (
        (["~task", "+task=unknown"], ["no task config is selected", "'custom'", "'pendulum'"]),
        (["task=custom", "family=no.such:Thing"], ["family='no.such:Thing'", "no module 'no'"]),
        (["task=custom", "task.family=no.such:Thing"], ["family='no.such:Thing'", "no module"]),
    ):
        out = subprocess.run(
            job + overrides, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120
        )
        assert out.returncode != 0
        for fragment in fragments:
            assert fragment in out.stderr, out.stderr[-2000:]
        assert not list(tmp_path.rglob("run_config.yaml")) and not list(tmp_path.rglob("*.pt"))
    registered = subprocess.run(
        [sys.executable, "-c", "import gymnasium, iwvi; gymnasium.make('iwvi/CartpoleSwingUp-v0')"],
        env=env,
        capture_output=True,
        text=True,
    )
    assert registered.returncode == 0, registered.stderr  # import iwvi registers the ids
