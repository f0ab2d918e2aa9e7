"""Two-stage optimisation (Algorithm 1): plain VAE, then penalised SAC planning.

It is the first iteration of the joint run, composed the same way (recipes/joint_opt.py):

    python recipes/two_stage.py task=pendulum seed=0
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig

from iwvi.trainers import programs
from joint_opt import run
from task_choice import task_family_alias


@hydra.main(config_path="config", config_name="two_stage", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run(cfg, programs.two_stage)


if __name__ == "__main__":
    sys.argv = task_family_alias(sys.argv)  # task.family=X is family=X
    main()
