"""How rarely the offline data of each covariate-shift regime visit the upright states.

For each regime of ``recipes/config/shift/`` and for its task's unshifted data, collects the
offline dataset the main job would (seed 0) and prints the share of its states within
``0.25π`` of upright (every angle dimension of the family) and the share of its tasks whose
episode comes within ``0.1π`` of upright. Collection only; no model is fitted (seconds).

    python recipes/shift_coverage.py
    python recipes/shift_coverage.py --seed 1
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDictBase

from iwvi.config import RunConfig, task_family
from iwvi.config.hydra import to_run_config
from iwvi.tasks import TaskFamily
from iwvi.trainers.run_dir import collect_run_dataset

CONFIG_DIR = Path(__file__).resolve().parent / "config"


def distance_to_upright(data: TensorDictBase, family: TaskFamily) -> torch.Tensor:
    """``[M, N]``: the largest distance (radians, in ``[0, π]``) of any angle to upright (0).

    Example:
        >>> from iwvi.tasks import ViscousPendulum
        >>> from tensordict import TensorDict
        >>> td = TensorDict(observation=torch.tensor([[[2 * math.pi, 0.0], [math.pi, 0.0]]]))
        >>> [round(d, 3) for d in distance_to_upright(td, ViscousPendulum())[0].tolist()]
        [0.0, 3.142]
    """
    angles = data["observation"][..., list(family.angle_dims)]
    wrapped = (angles + math.pi).remainder(2 * math.pi) - math.pi
    return wrapped.abs().amax(-1)


def coverage(config: RunConfig) -> tuple[float, float]:
    """Shares of the offline states near upright (< 0.25π) and of tasks reaching it (< 0.1π)."""
    family = task_family(config)
    data = collect_run_dataset(config, family)
    distance = distance_to_upright(data, family)
    near = (distance < 0.25 * math.pi).float().mean().item()
    reaching = (distance < 0.1 * math.pi).any(-1).float().mean().item()
    return near, reaching


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    regimes = sorted(p.stem for p in (CONFIG_DIR / "shift").glob("*.yaml"))
    print("| regime | task | states near upright | tasks reaching upright |")
    print("|---|---|---|---|")
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        for regime in regimes:
            task = regime.split("_")[0]
            for shift in (None, regime):
                overrides = [f"task={task}", f"seed={args.seed}"]
                overrides += [f"shift={shift}"] if shift else []
                near, reaching = coverage(to_run_config(compose("joint_opt", overrides=overrides)))
                name = f"`{shift}`" if shift else "family's law"
                print(f"| {name} | {task} | {100 * near:.2f}% | {100 * reaching:.0f}% |")


if __name__ == "__main__":
    main()
