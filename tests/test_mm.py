"""The MM step between outer iterations keeps the previous policy when the new one is worse
in the new model, and takes it otherwise (SPEC §9)."""

import torch

from iwvi.trainers import programs
from iwvi.trainers.phases import Plan
from test_trainer import make_trainer, tiny_config


class ReturnsPolicy:
    """A planner whose training ends on a given policy state (the rest is the real one)."""

    def __init__(self, planner, policy_state) -> None:
        self.planner, self.policy_state = planner, policy_state

    def train(self, progress: bool = True) -> dict:
        self.planner.warm_start(self.policy_state, mode="warm_optimizer")
        return {"transitions": 0, "loss_actor": 0.0, "loss_qvalue": 0.0}

    def __getattr__(self, name):
        return getattr(self.planner, name)


def still_policy(policy_state: dict) -> dict:
    """The same networks with the actor zeroed: its mean action is 0 everywhere."""
    actor = {
        k: torch.zeros_like(v) if k.startswith("actor_network") else v
        for k, v in policy_state["policy"].items()
    }
    return {"policy": actor, "optimizer": policy_state["optimizer"]}


def test_mm_step_keeps_the_better_of_the_new_and_the_previous_policy(tmp_path):
    config = tiny_config(outer=1)
    config.sac.total_transitions = 400
    config.objective.episodes = 16
    trainer = make_trainer(config, tmp_path, programs.two_stage)
    results = trainer.train()
    assert "mm" not in results["iterations"]["1"]  # nothing to compare with in iteration 1
    state, context = trainer.state, trainer.context
    planned, still = state.policy_state, still_policy(state.policy_state)
    objective = context.objective(state)

    def score(policy_state):
        state.policy_state = policy_state
        return objective.estimate(context.policy(state))

    scores = {"planned": score(planned), "still": score(still)}
    difference = scores["planned"].per_episode - scores["still"].per_episode
    stderr = float(difference.std() / difference.numel() ** 0.5)
    assert abs(float(difference.mean())) > stderr  # the two are told apart on these draws
    better, worse = (planned, still) if difference.mean() > 0 else (still, planned)

    build = context.default_planner
    for previous, new, accepted in ((better, worse, False), (worse, better, True)):
        state.policy_state = previous
        context.planner = lambda s, init, seed, prefix="sac", new=new: ReturnsPolicy(
            build(s, None, seed, prefix), new
        )
        state = Plan("it2/planning", 2).run(state, context)
        mm = state.results["iterations"]["2"]["mm"]
        assert mm["accepted"] is accepted
        assert mm["objective_new"] != mm["objective_previous"]
        if accepted:
            kept = state.policy_state["policy"]
            assert all(torch.equal(kept[k], v) for k, v in new["policy"].items())
        else:
            assert state.policy_state is previous


def test_no_mm_step_when_switched_off(tmp_path):
    config = tiny_config(outer=2)
    config.objective.accept_if_not_worse = False
    results = make_trainer(config, tmp_path).train()
    assert "mm" not in results["iterations"]["2"]
