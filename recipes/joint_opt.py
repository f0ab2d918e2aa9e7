"""Joint optimisation of the BAMDP model and the policy (Algorithm 2): the main job.

    python recipes/joint_opt.py                      # pendulum, seed 0, the paper's budgets
    python recipes/joint_opt.py task=cartpole seed=3
    python recipes/joint_opt.py logger.backend=csv sac.total_transitions=20000

Writes to ``runs/joint/<task>/seed<seed>/``: results.json (two-stage return = iteration 1,
joint return = the last iteration, per-task returns, bounds), checkpoint.pt (a rerun of the
same command resumes after the last finished phase), figures/*.png and the logs.
"""

from __future__ import annotations

import hydra
from omegaconf import DictConfig

from common import run


@hydra.main(config_path="config", config_name="joint_opt", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
