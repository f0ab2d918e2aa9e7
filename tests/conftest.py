"""Shared test setup and helpers: one torch thread, wandb off, tiny configs and trainers,
result comparisons without timings, and the tutorial pages' files and commands."""

import json
import os
import re
import shlex
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("WANDB_MODE", "disabled")

import torch
from hydra import compose, initialize_config_dir

import fault_injection
from iwvi.config import (
    BoundsConfig,
    DataConfig,
    EvalConfig,
    JointConfig,
    PenaltyConfig,
    RatioConfig,
    RunConfig,
    SACConfig,
)
from iwvi.data import collect_offline_dataset
from iwvi.models import ModelConfig
from iwvi.tasks import make_family
from iwvi.trainers import FitConfig, RunContext, Trainer, make_run_state, programs

torch.set_num_threads(1)


REPO = Path(__file__).resolve().parents[1]


def tiny_config(task: str = "pendulum", outer: int = 2, oracle: bool = False) -> RunConfig:
    fit = FitConfig(patience=3, max_epochs=8)
    return RunConfig(
        task=task,
        data=DataConfig(num_tasks=6, num_transitions=30, num_validation=2),
        model=ModelConfig(z_dim=1 if task == "pendulum" else 2, decoder_hidden=16),
        vae_fit=fit,
        penalty=PenaltyConfig(fit=fit),
        ratio=RatioConfig(fit=fit, oversample=2),
        sac=SACConfig(
            hidden=(16, 16), batch_size=16, warmup_transitions=40, total_transitions=80, num_envs=4
        ),
        joint=JointConfig(outer_iterations=outer, iw_iterations=2),
        eval=EvalConfig(num_tasks=4),
        bounds=BoundsConfig(random=True, oracle=oracle, oracle_transitions=80),
        progress=False,
    )


def make_trainer(config: RunConfig, run_dir, program=programs.joint) -> Trainer:
    family = make_family(config.task)
    data = collect_offline_dataset(
        family, config.data.num_tasks, config.data.num_transitions, seed=0
    )
    state = make_run_state(config, family, data)
    return Trainer(program(config), state, RunContext(config, family), run_dir)


class Interrupt(Exception):
    pass


TINY_OVERRIDES = [
    "data.num_tasks=6",
    "data.num_transitions=30",
    "data.num_validation=2",
    "model.decoder_hidden=16",
    "vae_fit.patience=3",
    "vae_fit.max_epochs=8",
    "penalty.fit.patience=3",
    "penalty.fit.max_epochs=8",
    "ratio.fit.patience=3",
    "ratio.fit.max_epochs=8",
    "ratio.oversample=2",
    "sac.hidden=[16,16]",
    "sac.batch_size=16",
    "sac.warmup_transitions=40",
    "sac.total_transitions=400",
    "sac.num_envs=4",
    "joint.iw_iterations=2",
    "eval.num_tasks=4",
    "logger.backend=csv",
    "progress=false",
]


CONFIG_DIR = str(REPO / "recipes" / "config")


TIMING_KEYS = {
    *("seconds", "cpu_seconds", "fit_seconds", "total_seconds", "total_cpu_seconds"),
    "peak_rss_mb",
    "provenance",  # when, where and from which command each start ran
}


def without_timings(value):
    """``value`` with every wall-clock entry removed (all else must match exactly)."""
    if isinstance(value, dict):
        return {k: without_timings(v) for k, v in value.items() if k not in TIMING_KEYS}
    if isinstance(value, list):
        return [without_timings(v) for v in value]
    return value


def assert_same_results(a: dict, b: dict) -> None:
    """Bit-identical results but for the timings (NaN, e.g. no finished episode, equals NaN)."""
    a, b = without_timings(a), without_timings(b)
    assert a.keys() == b.keys()
    for key in a:
        assert json.dumps(a[key], sort_keys=True) == json.dumps(b[key], sort_keys=True), key


def kill_env(**extra: str) -> dict[str, str]:
    """The environment of a recipe run that can import tests/fault_injection.py."""
    path = os.pathsep.join(filter(None, [str(REPO / "tests"), os.environ.get("PYTHONPATH")]))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": path, **extra}
    if fault_injection.KILL_AT_ENV not in extra:
        env.pop(fault_injection.KILL_AT_ENV, None)
    return env


def compose_joint(*overrides: str):
    """The joint_opt recipe's config with ``overrides``, as the command line would give it."""
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose("joint_opt", overrides=list(overrides))


class Payload:
    """Unpickling this creates ``marker``: what a planted file would do to whoever opens it."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


TINY_ORACLE_SAC = SACConfig(
    hidden=(16, 16),
    batch_size=16,
    warmup_transitions=16,
    total_transitions=96,
    num_envs=4,
    check_every=32,
)


# -- the main job, as a user runs it ------------------------------------------------------------
def page_files(page: Path) -> dict[str, str]:
    """``{file name: code}`` of the page's ```py title="NAME" blocks."""
    pattern = re.compile(r'^```py title="([\w.]+)"\n(.*?)^```$', re.M | re.S)
    return dict(pattern.findall(page.read_text()))


def page_command(page: Path) -> list[str]:
    """The arguments of the page's ``recipes/joint_opt.py`` command."""
    text = page.read_text().replace("\\\n", " ")
    line = next(line for line in text.splitlines() if "/recipes/joint_opt.py task=" in line)
    words = shlex.split(line)
    return words[words.index(next(w for w in words if w.endswith("recipes/joint_opt.py"))) + 1 :]
