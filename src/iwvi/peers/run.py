"""A peer's whole run: the main job's dataset and evaluation tasks, the belief of its model
for a context-conditioned peer, the training, and ``results.json``.

The main job's run directory (``run_dir``) gives everything the peer shares with it: the
config (``run_config.yaml``), the offline dataset, the evaluation tasks (the same
``eval.num_tasks`` and seed, so per-task returns pair) and, for ``context=belief``, the
model whose online belief the peer reads. A directory that does not exist yet is started
as the main job would start it (its ``run_config.yaml`` and dataset, same config, same seed),
so the main job run there later uses the same data. The peer writes only below
``<run_dir>/peers/``.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from tensordict import TensorDictBase
from torchrl.data import Bounded

from iwvi.config import RunConfig, eval_kwargs
from iwvi.config.peer import PeerRunConfig
from iwvi.data.validate import DatasetError
from iwvi.evaluation.bounds import evaluate_bounds
from iwvi.evaluation.figures import plot_peer_curve
from iwvi.evaluation.real import evaluate_in_real_bamdp
from iwvi.models.belief import BeliefUpdater
from iwvi.peers.data import BELIEF_KEYS, peer_transitions, prefix_beliefs
from iwvi.peers.learners import PeerLearner
from iwvi.peers.nets import make_peer_nets
from iwvi.peers.training import train_peer
from iwvi.planning import native_bf16
from iwvi.tasks.base import TaskFamily
from iwvi.trainers import RunContext, Trainer, make_run_state, programs
from iwvi.trainers.checkpoint import ensure_writable_dir, load_checkpoint, save_checkpoint
from iwvi.trainers.loading import load_run, load_run_config
from iwvi.trainers.provenance import record_start_file
from iwvi.trainers.run_dir import config_conflicts, make_offline_data, prepare_run_dir
from iwvi.trainers.state import RunState
from iwvi.utils.logging import SafeLogger
from iwvi.utils.runlock import RunLock
from iwvi.utils.threads import ThreadPlan, torch_threads

__all__ = [
    "PEER_KEYS",
    "MainRun",
    "main_returns",
    "open_main_run",
    "paired",
    "peer_belief",
    "run_peer",
]

PEER_KEYS = ("algo", "context", "peer")
"""The settings of a peer's config that are not the main job's."""

MODEL_DIR = "peers/model"
"""Where a context-conditioned peer fits the main job's plain model when the run has none."""


@dataclass
class MainRun:
    """What a peer shares with the main job's run."""

    config: RunConfig
    family: TaskFamily
    data: TensorDictBase
    run_dir: Path


def main_config(config: PeerRunConfig) -> RunConfig:
    """The main job's config inside a peer's (its fields without :data:`PEER_KEYS`)."""
    fields = {f.name: getattr(config, f.name) for f in dataclasses.fields(RunConfig)}
    return RunConfig(**fields)


def open_main_run(config: PeerRunConfig, settings: dict[str, Any]) -> MainRun:
    """The main job's run at ``config.run_dir``: its saved config and dataset, or, where the
    directory does not exist, a start made as the main job would make it (``settings``: the
    resolved Hydra config of the peer, written without :data:`PEER_KEYS`).

    Raises:
        DatasetError: the directory holds a run without its dataset, or no run at all.
    """
    run_dir = Path(config.run_dir)
    if (run_dir / "run_config.yaml").is_file():
        main = load_run_config(run_dir)
        if not main.data.path and not (run_dir / "offline_data").is_dir():
            raise DatasetError(
                f"run_dir {str(run_dir)!r} holds a run but no offline_data/ (and its config "
                "has no data.path): expected the dataset recipes/joint_opt.py saved there"
            )
    elif run_dir.exists() and any(p.name != "peers" for p in run_dir.iterdir()):
        raise DatasetError(
            f"run_dir {str(run_dir)!r} holds no run of recipes/joint_opt.py (no "
            "run_config.yaml) and no dataset; pass the main job's run directory, or a new "
            "one to collect the dataset as the main job would"
        )
    else:
        main = main_config(config)
        prepare_run_dir(main, {k: v for k, v in settings.items() if k not in PEER_KEYS})
    main.progress = config.progress  # runtime-only: not in run_config.yaml
    family, data = make_offline_data(main, run_dir)
    return MainRun(main, family, data, run_dir)


def fit_plain_model(run: MainRun, threads: ThreadPlan) -> RunState:
    """The main job's first phases up to and including ``it1/penalty`` (its plain VAE, û
    and β⁰), run with the main job's phase seeds in ``<run_dir>/peers/model`` (resumable;
    a second peer of the run reuses it)."""
    phases = programs.PROGRAMS.get(run.config.name, programs.joint)(run.config)
    stop = [phase.name for phase in phases].index("it1/penalty") + 1
    model_dir = ensure_writable_dir(run.run_dir / MODEL_DIR)
    torch.manual_seed(run.config.seed)
    state = make_run_state(run.config, run.family, run.data)
    with RunLock(model_dir):
        trainer = Trainer(
            phases[:stop], state, RunContext(run.config, run.family, threads=threads), model_dir
        )
        trainer.train()
    return trainer.state


def peer_belief(
    run: MainRun, fit_model: bool, threads: ThreadPlan
) -> tuple[BeliefUpdater, dict[str, Any]]:
    """The online belief of the main job's model, and where that model came from.

    The model is the run checkpoint's (the agent the main job ended with, or where it
    stopped) once it has a β⁰; otherwise, with ``fit_model``, the plain model of
    :func:`fit_plain_model`.
    """
    state, source = None, run.run_dir / "checkpoint.pt"
    if source.is_file():
        _, _, state = load_run(run.run_dir)
    if state is None or state.prior is None:
        if not fit_model:
            raise FileNotFoundError(
                f"context=belief needs the main job's fitted model: {str(source)!r} is missing "
                "or holds no β⁰ yet; run recipes/joint_opt.py there first, or pass "
                "peer.fit_model=true"
            )
        state, source = fit_plain_model(run, threads), run.run_dir / MODEL_DIR / "checkpoint.pt"
    belief = RunContext(run.config, run.family).belief(state)
    return belief, {"checkpoint": str(source), "phases": list(state.results["phases"])}


def main_returns(results_path: Path) -> dict[str, list[float]]:
    """The per-task returns of the main job's two-stage and joint policies, where its
    ``results.json`` has them."""
    if not results_path.is_file():
        return {}
    results = json.loads(results_path.read_text())
    iterations = results.get("iterations", {})
    chosen = {"two_stage": "1"}
    if "joint_iteration" in results:
        chosen["joint"] = str(results["joint_iteration"])
    return {
        name: iterations[k]["eval"]["per_task"]
        for name, k in chosen.items()
        if "eval" in iterations.get(k, {})
    }


def paired(per_task: list[float], others: dict[str, list[float]]) -> dict[str, dict[str, float]]:
    """Paired differences (peer − method) on the same tasks: mean and standard error.

    Example:
        >>> paired([1.0, 2.0, 3.0], {"joint": [0.0, 2.0, 1.0]})
        {'joint': {'mean': 1.0, 'stderr': 0.5773502588272095}}
    """
    peer, out = torch.tensor(per_task), {}
    for name, returns in others.items():
        diff = peer - torch.tensor(returns)
        out[name] = {"mean": float(diff.mean()), "stderr": float(diff.std() / len(diff) ** 0.5)}
    return out


def _check_peer_dir(out_dir: Path, identity: dict[str, Any], overwrite: bool) -> None:
    """Refuses a peer directory that holds another config's peer (``overwrite`` starts afresh)."""
    saved = out_dir / "peer_config.yaml"
    if saved.is_file():
        earlier = OmegaConf.to_container(OmegaConf.load(saved), resolve=True)
        conflicts = config_conflicts(earlier, identity, former={})
        if conflicts and not overwrite:
            raise FileExistsError(
                f"{str(out_dir)!r} holds a peer with other settings ({'; '.join(conflicts[:3])}); "
                "pass overwrite=true to replace it"
            )
        if conflicts:
            for name in ("checkpoint.pt", "results.json"):
                (out_dir / name).unlink(missing_ok=True)
    saved.write_text(OmegaConf.to_yaml(OmegaConf.create(identity)))


def run_peer(
    config: PeerRunConfig,
    run: MainRun,
    threads: ThreadPlan,
    logger: SafeLogger | None = None,
) -> dict[str, Any]:
    """Trains and evaluates the peer of ``config`` on ``run``; writes
    ``<run_dir>/peers/<algo>-<context>/results.json`` (a rerun resumes at its last
    evaluation) and ``figures/peer_curve.png``; returns the results."""
    out_dir = ensure_writable_dir(run.run_dir / "peers" / config.peer_name)
    identity = {"algo": config.algo, "context": config.context}
    identity["peer"] = dataclasses.asdict(config.peer)
    _check_peer_dir(out_dir, identity, config.overwrite)
    family, main = run.family, run.config
    beliefs, model = None, None
    with torch_threads(threads.other):
        if config.context == "belief":
            belief, model = peer_belief(run, config.peer.fit_model, threads)
            beliefs = prefix_beliefs(belief, run.data)
        else:
            belief = None
        transitions = peer_transitions(run.data, beliefs)
        random = evaluate_bounds(family, eval_kwargs(main), random=True)["random"]
    obs_keys = ["observation", *(BELIEF_KEYS if beliefs is not None else ())]
    samples = torch.cat([transitions.get(key) for key in obs_keys], -1)
    spec = Bounded(family.action_low, family.action_high, shape=(family.action_dim,))
    angles = family.angle_dims if main.sac.angle_features else ()
    bf16 = native_bf16(main.device) if config.peer.bf16 is None else config.peer.bf16
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(main.seed)
        nets = make_peer_nets(config.algo, obs_keys, samples, spec, config.peer.hidden, angles)
    learner = PeerLearner(config.algo, nets, spec, config.peer, main.gamma, bf16=bf16)

    def evaluate(actor):
        with torch_threads(threads.other):
            return evaluate_in_real_bamdp(family, actor, belief=belief, **eval_kwargs(main))

    progress_path = out_dir / "checkpoint.pt"
    resume = load_checkpoint(progress_path) if progress_path.exists() else None
    provenance = record_start_file(out_dir / "starts.json", config, resumed=resume is not None)
    with torch_threads(threads.update):
        trained = train_peer(
            learner,
            transitions,
            evaluate,
            config.peer,
            seed=main.seed * 1_000_003 + 17,
            log_scalar=None if logger is None else logger.log_scalar,
            checkpoint=lambda state: save_checkpoint(state, progress_path),
            resume=resume,
            progress=config.progress,
        )
    last = trained["last"]
    methods = main_returns(run.run_dir / "results.json")
    results = {
        "peer": config.peer_name,
        "algo": config.algo,
        "context": config.context,
        "task": main.task,
        "seed": main.seed,
        "return": last["mean"],
        "last": last,
        "history": trained["history"],
        "random": random,
        "paired": paired(last["per_task"], methods),
        "model": model,
        "bf16": bf16,
        "train_seconds": trained["train_seconds"],
        "provenance": provenance,
    }
    (out_dir / "results.json").write_text(json.dumps(results, indent=2))
    (out_dir / "starts.json").unlink()
    references = {"random": random["mean"]}
    references.update({name: sum(r) / len(r) for name, r in methods.items()})
    figure = plot_peer_curve(
        trained["history"],
        out_dir / "figures" / "peer_curve.png",
        title=f"{config.peer_name} on {main.task}, seed {main.seed}",
        references=references,
    )
    if logger is not None:
        logger.log_image("figures/peer_curve", figure, step=trained["gradient_steps"])
        logger.log_summary({"peer/return": last["mean"], "bounds/random": random["mean"]})
    return results
