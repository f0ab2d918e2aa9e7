"""The offline-RL peers: each learns on a tiny dataset, the belief of an offline prefix is
the online updater's, the evaluation pairs with the main job's, resumes are exact, and bad
input stops before any work."""

import copy
import json
import subprocess
import sys

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import RandomPolicy

from conftest import CONFIG_DIR, REPO, TINY_OVERRIDES, compose_joint
from iwvi.config import PEER_ALGOS, PeerConfig, PeerRunConfig, eval_kwargs
from iwvi.config.hydra import settings, to_run_config
from iwvi.data import DatasetError, collect_offline_dataset
from iwvi.envs import BeliefTransform
from iwvi.evaluation import evaluate_in_real_bamdp, make_evaluation_env
from iwvi.models import BAMDPModel
from iwvi.models.belief import GridBelief
from iwvi.peers import PeerLearner, make_peer_nets, peer_transitions, prefix_beliefs
from iwvi.peers.run import PEER_KEYS, main_config, open_main_run, run_peer
from iwvi.peers.training import train_peer
from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
from iwvi.trainers.run_dir import prepare_run_dir
from iwvi.utils.threads import ThreadPlan

PEER_TINY = ["peer.hidden=[32,32]", "peer.batch_size=64", "peer.gradient_steps=40"]
PEER_TINY += ["peer.eval_every=20", "peer.bf16=false"]


def compose_peer(*overrides: str):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return compose("baselines", overrides=[*TINY_OVERRIDES, *PEER_TINY, *overrides])


def tiny_learner(algo: str, transitions, steps: int = 300) -> PeerLearner:
    spec = Bounded(-2.0, 2.0, shape=(1,))
    torch.manual_seed(0)
    nets = make_peer_nets(algo, ["observation"], transitions["observation"], spec, (32, 32))
    config = PeerConfig(batch_size=64, lr=1e-3, gradient_steps=steps)
    return PeerLearner(algo, nets, spec, config, gamma=0.9)


@pytest.mark.parametrize("algo", PEER_ALGOS)
def test_each_peer_lowers_its_loss_on_a_tiny_dataset(algo):
    data = collect_offline_dataset(ViscousPendulum(), num_tasks=8, num_transitions=40, seed=1)
    transitions = peer_transitions(data)
    learner = tiny_learner(algo, transitions)
    watched = "loss_bc" if algo == "bc" else "loss_qvalue"
    batch = transitions[
        torch.randperm(len(transitions), generator=torch.Generator().manual_seed(0))[:64]
    ]
    seen = []
    for step in range(1, 301):
        seen.append(float(learner.update(batch, step)[watched]))
    first, last = sum(seen[:20]) / 20, sum(seen[-20:]) / 20
    assert last < 0.7 * first, (algo, first, last)


def test_cql_behaviour_cloning_steps_replace_the_actor_loss():
    data = collect_offline_dataset(ViscousPendulum(), num_tasks=4, num_transitions=20, seed=1)
    transitions = peer_transitions(data)
    spec = Bounded(-2.0, 2.0, shape=(1,))
    nets = make_peer_nets("cql", ["observation"], transitions["observation"], spec, (16,))
    from iwvi.config.peer import CQLSettings

    learner = PeerLearner("cql", nets, spec, PeerConfig(cql=CQLSettings(bc_steps=2)), 0.9)
    assert "loss_actor_bc" in learner.update(transitions[:32], step=2)
    assert "loss_actor" in learner.update(transitions[:32], step=3)


def test_prefix_beliefs_equal_the_online_updater_along_each_episode():
    """Two real episodes per task, back to back: the belief before step t is what the
    BeliefTransform of the evaluation env holds after the episode's first t transitions."""
    family = ViscousPendulum()
    torch.manual_seed(0)
    model = BAMDPModel(2, 1)
    belief = GridBelief(model.decoder, torch.tensor([0.3]), torch.tensor([-0.5]), grid_size=24)
    episodes = []
    for seed in (3, 4):
        env = TransformedEnv(TaskFamilyEnv(family, batch_size=[5]), BeliefTransform(belief))
        env.set_seed(seed)
        episodes.append(env.rollout(7, RandomPolicy(env.action_spec), break_when_any_done=False))
    rollout = torch.cat(episodes, 1)
    done = torch.zeros(5, 14, 1, dtype=torch.bool)
    done[:, 6] = True  # the first episode ends after its 7th transition
    data = TensorDict(
        {
            "observation": rollout["observation"],
            "action": rollout["action"],
            ("next", "observation"): rollout["next", "observation"],
            ("next", "reward"): rollout["next", "reward"],
            ("next", "done"): done,
        },
        batch_size=[5, 14],
    )
    beliefs = prefix_beliefs(belief, data)
    for key in ("loc", "log_var"):
        torch.testing.assert_close(beliefs["belief", key], rollout["belief", key])
        torch.testing.assert_close(beliefs["next", "belief", key], rollout["next", "belief", key])
    assert not torch.equal(beliefs["belief", "loc"][:, 1], beliefs["belief", "loc"][:, 0])


def test_a_resumed_peer_matches_an_uninterrupted_one():
    data = collect_offline_dataset(ViscousPendulum(), num_tasks=6, num_transitions=20, seed=2)
    transitions = peer_transitions(data)
    config = PeerConfig(batch_size=32, gradient_steps=30, eval_every=10, hidden=[16])

    def evaluate(actor):
        return evaluate_in_real_bamdp(ViscousPendulum(), actor, num_tasks=3, seed=5)

    saved = []
    whole = train_peer(
        tiny_learner("td3bc", transitions),
        transitions,
        evaluate,
        config,
        seed=7,
        checkpoint=lambda state: saved.append(copy.deepcopy(state)),
        progress=False,
    )
    resumed = train_peer(
        tiny_learner("td3bc", transitions),
        transitions,
        evaluate,
        config,
        seed=7,
        resume=saved[0],
        progress=False,
    )
    assert [h["mean"] for h in resumed["history"]] == [h["mean"] for h in whole["history"]]
    assert resumed["last"]["per_task"] == whole["last"]["per_task"]
    assert whole["last"]["step"] == 30 and len(whole["history"]) == 3


def test_a_bad_algo_stops_at_once_naming_the_peers(tmp_path):
    with pytest.raises(
        ValueError, match=r"algo='awac'; expected one of \('td3bc', 'iql', 'cql', 'bc'\)"
    ):
        to_run_config(compose_peer("algo=awac", f"run_dir={tmp_path}/run"))
    out = subprocess.run(
        [
            sys.executable,
            str(REPO / "recipes" / "baselines.py"),
            "algo=awac",
            f"run_dir={tmp_path}/cli",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert out.returncode != 0 and "expected one of ('td3bc', 'iql', 'cql', 'bc')" in out.stderr
    # Hydra made its job folder; the recipe wrote nothing (no dataset, no run config)
    assert not (tmp_path / "cli" / "offline_data").exists()
    assert not (tmp_path / "cli" / "run_config.yaml").exists()
    with pytest.raises(ValueError, match="context='task'; expected one of"):
        PeerRunConfig(context="task")


def test_a_run_dir_without_a_dataset_is_refused(tmp_path):
    cfg = compose_peer(f"run_dir={tmp_path}/run")
    config = to_run_config(cfg)
    main_settings = {k: v for k, v in settings(cfg).items() if k not in PEER_KEYS}
    prepare_run_dir(main_config(config), main_settings)  # a run's config; its dataset is gone
    with pytest.raises(DatasetError, match="holds a run but no offline_data/"):
        open_main_run(config, settings(cfg))
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("not a run")
    cfg = compose_peer(f"run_dir={tmp_path}/other")
    with pytest.raises(DatasetError, match=r"holds no run of recipes/joint_opt\.py"):
        open_main_run(to_run_config(cfg), settings(cfg))


@pytest.mark.slow
def test_peers_evaluate_on_the_main_jobs_tasks_and_pair_with_it(tmp_path):
    """A tiny two-stage main job, then a context-free and a belief-conditioned peer on its
    run directory: the same random baseline and evaluation tasks, the paired difference
    against the main job's per-task returns, and the belief of the run's own model."""
    import joint_opt
    from iwvi.trainers import programs

    run_dir = tmp_path / "run"
    main_results = joint_opt.run(
        compose_joint(*TINY_OVERRIDES, f"run_dir={run_dir}"), programs.two_stage
    )
    for context in ("none", "belief"):
        cfg = compose_peer(f"run_dir={run_dir}", "algo=td3bc", f"context={context}")
        config = to_run_config(cfg)
        run = open_main_run(config, settings(cfg))
        results = run_peer(config, run, ThreadPlan())
        assert results == json.loads(
            (run_dir / "peers" / f"td3bc-{context}" / "results.json").read_text()
        )
        assert results["random"]["per_task"] == main_results["bounds"]["random"]["per_task"]
        env = make_evaluation_env(
            run.family,
            **{k: v for k, v in eval_kwargs(run.config).items() if k in ("num_tasks", "seed")},
        )
        assert results["last"]["task_params"] == env.fixed_params.tolist()
        two_stage = torch.tensor(main_results["iterations"]["1"]["eval"]["per_task"])
        diff = torch.tensor(results["last"]["per_task"]) - two_stage
        assert results["paired"]["two_stage"]["mean"] == pytest.approx(float(diff.mean()))
        assert [h["step"] for h in results["history"]] == [20, 40]
    assert results["model"]["checkpoint"] == str(run_dir / "checkpoint.pt")
    assert not (run_dir / "peers" / "model").exists()  # the run's own model was used


@pytest.mark.slow
def test_a_belief_peer_without_a_run_fits_the_main_jobs_plain_model(tmp_path):
    """Where no main job has run, the peer collects the main job's dataset and fits its
    first phases with its seeds: the model equals the main job's plain model."""
    import joint_opt
    from iwvi.trainers import load_run, programs
    from iwvi.trainers.checkpoint import load_checkpoint

    joint_opt.run(
        compose_joint(*TINY_OVERRIDES, f"run_dir={tmp_path / 'main'}"), programs.two_stage
    )
    cfg = compose_peer(f"run_dir={tmp_path / 'fresh'}", "algo=bc", "context=belief")
    config = to_run_config(cfg)
    results = run_peer(config, open_main_run(config, settings(cfg)), ThreadPlan())
    assert results["model"]["phases"] == ["bounds", "it1/vae", "it1/penalty"]
    fitted = load_checkpoint(tmp_path / "fresh" / "peers" / "model" / "checkpoint.pt")["model"]
    _, _, main_state = load_run(tmp_path / "main")
    for name, value in main_state.model.state_dict().items():
        assert torch.equal(fitted[name], value), name
