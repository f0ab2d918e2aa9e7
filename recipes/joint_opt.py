"""Joint optimisation of the BAMDP model and the policy (Algorithm 2): the main job.

    python recipes/joint_opt.py                      # pendulum, seed 0, the paper's budgets
    python recipes/joint_opt.py task=cartpole seed=3
    python recipes/joint_opt.py logger.backend=csv sac.total_transitions=20000

Writes to ``runs/joint/<task>/seed<seed>/``: results.json (two-stage return = iteration 1,
joint return = the last iteration, per-task returns, bounds), checkpoint.pt (a rerun of the
same command resumes after the last finished phase), figures/*.png and the logs.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

import hydra
import torch
from omegaconf import DictConfig

from common import make_run_logger, print_summary
from iwvi.config import RunConfig
from iwvi.config.hydra import settings
from iwvi.trainers import RunContext, Trainer, make_run_state, programs
from iwvi.trainers.hooks import (
    register_figure_hooks,
    register_hooks_by_path,
    register_progress_hooks,
)
from iwvi.trainers.phases import Phase
from iwvi.trainers.run_dir import make_offline_data, prepare_run_dir
from iwvi.utils import summary_scalars
from startup import started
from task_choice import task_family_alias


def run(cfg: DictConfig, program: Callable[[RunConfig], list[Phase]] = programs.joint) -> dict:
    """config → run directory and logger → data → components → phases → trainer.train()."""
    with started(cfg) as (config, threads):  # checked config, threads, the run lock
        run_dir = prepare_run_dir(config, settings(cfg))  # refuses another config's run
        logger = make_run_logger(config, run_dir, cfg)
        torch.manual_seed(config.seed)
        family, data = make_offline_data(config, run_dir)  # collected once, then reloaded
        state = make_run_state(config, family, data)  # BAMDP model, û, ŵ: pass your own here
        context = RunContext(config, family, logger, threads=threads)  # belief and planner builders
        trainer = Trainer(program(config), state, context, run_dir)
        register_progress_hooks(trainer)
        register_figure_hooks(trainer, run_dir / "figures")
        register_hooks_by_path(trainer, config.hooks)  # the user's own ops, by import path
        results = trainer.train()  # resumes after the last checkpointed phase
        if context.logger is not None:  # bounds and final returns as summary scalars
            context.logger.log_summary(summary_scalars(results))
    print_summary(results, run_dir)
    return results


@hydra.main(config_path="config", config_name="joint_opt", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run(cfg, programs.joint)


if __name__ == "__main__":
    sys.argv = task_family_alias(sys.argv)  # task.family=X is family=X
    main()
