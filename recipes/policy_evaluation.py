"""Policy evaluation (Sect. V-A): predicting a fixed policy's behaviour, plain vs IW VI.

The target policy swings the pendulum up and holds it, designed for zero viscosity. The
run is the policy-evaluation phase list with that policy fixed: iteration 1 fits the plain
VAE, iteration 2 runs the importance-weighted rounds of Algorithm 3 with the target
policy's simulated occupancy.
After the plain fit and after the last weighted fit, the policy runs from (π, 0) in each of
the 100 offline tasks, in the real MDP and in the model with z = μ_m:

    python recipes/policy_evaluation.py seed=0
    python recipes/policy_evaluation.py -m seed=0,1,2,3,4 hydra/launcher=joblib hydra.launcher.n_jobs=2

Writes to ``runs/policy_evaluation/pendulum/seed<seed>/``: results.json (``prediction``:
per-task real and predicted discounted returns and their error, plain vs weighted; encoder
Spearman correlations), checkpoint.pt, and figures/fig1..fig5 (behaviour grids, log ŵ on the
offline data, encoder mean vs viscosity).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig

from common import make_run_logger
from iwvi.config import PolicyEvaluationRunConfig
from iwvi.config.hydra import settings
from iwvi.evaluation.controllers import pendulum_swing_up_policy
from iwvi.evaluation.figures import (
    plot_behaviour_grid,
    plot_encoding_vs_params,
    plot_offline_log_ratio,
)
from iwvi.evaluation.prediction import predict_behaviour, real_behaviour
from iwvi.trainers import RunContext, RunState, Trainer, make_run_state, programs
from iwvi.trainers.hooks import (
    register_figure_hooks,
    register_hooks_by_path,
    register_progress_hooks,
)
from iwvi.trainers.phases import Phase
from iwvi.trainers.run_dir import make_offline_data, prepare_run_dir
from startup import started


def register_prediction_hooks(trainer: Trainer, config: PolicyEvaluationRunConfig) -> None:
    """After the plain fit and the last weighted fit: predict, score, draw Figs. 1–5."""
    figures = Path(config.run_dir) / "figures"
    last_fit = f"it{config.joint.outer_iterations}/iw{config.joint.iw_iterations - 1}/vae"
    labels = {"it1/vae": "standard_vi", last_fit: "iw_vi"}
    numbers = {"standard_vi": (1, 4), "iw_vi": (2, 5)}
    context = trainer.context
    family, logger = context.family, context.logger

    def predict(state: RunState, phase: Phase) -> None:
        if phase.name not in labels:
            return
        label = labels[phase.name]
        params = state.data["task_params"][:, 0]
        prediction = predict_behaviour(
            context.learned_bamdp(state),
            params,
            state.target_policy,
            config.prediction.initial_state,
            samples=config.prediction.samples,
            gamma=config.gamma,
            seed=config.seed,
        )
        summary = prediction.summary()
        state.results.setdefault("prediction", {})[label] = summary
        context.log_scalar(f"prediction/{label}/return_mae", summary["return_mae"], state.completed)
        fig_behaviour, fig_mu = numbers[label]
        title = "standard VI" if label == "standard_vi" else "importance-weighted VI"
        nv = config.data.num_validation
        paths = {
            "behaviour": plot_behaviour_grid(
                prediction.real,
                prediction.simulated,
                figures / f"fig{fig_behaviour}_{label}_behaviour.png",
                state_names=family.state_names,
                title=f"{title}: real (black) vs predicted (colours); first {nv} tasks: "
                f"validation; return MAE {summary['return_mae']:.2f}",
            ),
            "mu_vs_params": plot_encoding_vs_params(
                state.task_loc,
                params,
                family.param_names,
                figures / f"fig{fig_mu}_{label}_mu_vs_viscosity.png",
                title=f"{title}: encoder mean vs viscosity",
                num_validation=nv,
            ),
        }
        if logger is not None:
            for name, path in paths.items():
                logger.log_image(f"prediction/{label}/{name}", path, step=state.completed)

    def log_ratio_figure(state: RunState, phase: Phase) -> None:
        """Fig. 3 from the final state (so a rerun of a finished run redraws it)."""
        params = state.data["task_params"][:, 0]
        real, _ = real_behaviour(
            family, params, state.target_policy, config.prediction.initial_state, seed=config.seed
        )
        path = plot_offline_log_ratio(
            state.data["observation"],
            state.ratio_weight.log(),
            figures / "fig3_log_w.png",
            title="log ŵ on the offline data (last IW round), target policy in black",
            overlay=real,
        )
        if logger is not None:
            logger.log_image("prediction/iw_vi/log_w", path, step=state.completed)

    trainer.register_op("post_model_fit", predict)
    trainer.register_op("post_train", log_ratio_figure)


def check_policy_evaluation(config: PolicyEvaluationRunConfig) -> None:
    """The experiment's own settings: the pendulum and two outer iterations."""
    if config.task != "pendulum":
        raise ValueError(f"task={config.task!r}; the policy-evaluation target is the pendulum's")
    if config.joint.outer_iterations != 2:
        raise ValueError(
            f"joint.outer_iterations={config.joint.outer_iterations}; expected 2 "
            "(plain VI, then the importance-weighted rounds)"
        )


def run_policy_evaluation(cfg: DictConfig) -> dict:
    """The whole job: data, fixed-policy trainer with its hooks, results.json."""
    with started(cfg, check_policy_evaluation) as (config, threads):
        run_dir = prepare_run_dir(config, settings(cfg))
        logger = make_run_logger(config, run_dir, cfg)
        torch.manual_seed(config.seed)
        family, data = make_offline_data(config, run_dir)
        target = pendulum_swing_up_policy(config.prediction.target_viscosity)
        state = make_run_state(config, family, data, target_policy=target)
        phases = programs.policy_evaluation(config)  # Plan and Evaluate swapped for a fixed policy
        context = RunContext(config, family, logger, threads=threads)
        trainer = Trainer(phases, state, context, run_dir)
        register_progress_hooks(trainer)
        register_figure_hooks(trainer, run_dir / "figures")
        register_prediction_hooks(trainer, config)
        register_hooks_by_path(trainer, config.hooks)
        results = trainer.train()
    summary = {
        label: {"return_mae": entry["return_mae"], "return_rmse": entry["return_rmse"]}
        for label, entry in results.get("prediction", {}).items()
    }
    print(json.dumps(summary, indent=2))
    print(f"results: {run_dir / 'results.json'}", file=sys.stderr)
    return results


@hydra.main(config_path="config", config_name="policy_evaluation", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_policy_evaluation(cfg)


if __name__ == "__main__":
    main()
