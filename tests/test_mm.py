"""The MM step between outer iterations: the new agent replaces the previous one only if the
bound does not fall over the whole iteration (``objective.mm_test="iteration"``), or only if
the policy step does not lower it (``"policy"``); a kept agent acts exactly as before, and
``joint.stop="kept"`` ends the loop there."""

import torch

from conftest import make_trainer, tiny_config
from iwvi.trainers import programs
from iwvi.trainers.phases import Plan


class ReturnsPolicy:
    """A :class:`~iwvi.planning.Planner` whose training ends on a given policy state: a SAC
    planner that loads it instead of learning."""

    transitions = 0

    def __init__(self, planner, policy_state) -> None:
        self.planner, self.policy_state = planner, policy_state

    @property
    def policy(self):
        return self.planner.policy

    def train(self, progress: bool = True, **kwargs) -> dict:
        self.planner.warm_start(self.policy_state, mode="warm_optimizer")
        return {"transitions": 0, "loss_actor": 0.0, "loss_qvalue": 0.0}

    def warm_start_state(self) -> dict:
        return self.planner.warm_start_state()

    def load_phase_state(self, state) -> None:
        raise AssertionError("these runs are never resumed inside a phase")

    def report(self) -> dict:
        return {}


def keeps_its_start(context) -> None:
    """Makes every later planning phase return the policy it was warm-started from."""
    build = context.default_planner

    def planner(state, init, seed, prefix="sac"):
        if state.policy_state is None:  # iteration 1 plans as usual
            return build(state, init, seed, prefix)
        return ReturnsPolicy(build(state, None, seed, prefix), state.policy_state)

    context.planner = planner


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
    for test in ("policy", "iteration"):
        config.objective.mm_test = test
        for previous, new, accepted in ((better, worse, False), (worse, better, True)):
            state.policy_state = previous
            state.kept_agent = state.agent_state()  # the iteration starts in this same model
            context.planner = lambda s, init, seed, prefix="sac", new=new: ReturnsPolicy(
                build(s, None, seed, prefix), new
            )
            state = Plan("it2/planning", 2).run(state, context)
            mm = state.results["iterations"]["2"]["mm"]
            assert mm["test"] == test and mm["accepted"] is accepted
            assert mm["objective_new"] != mm["objective_previous"]
            # one model: the model step is exactly zero on common random numbers
            assert mm["model_step"] == 0.0 and mm["objective_start"] == mm["objective_previous"]
            assert mm["iteration_step"] == mm["policy_step"]
            kept = state.policy_state["policy"]
            expected = new if accepted else previous
            assert all(torch.equal(kept[k], v) for k, v in expected["policy"].items())
            assert state.kept_agent["policy_state"]["policy"].keys() == kept.keys()


def lower_the_new_bound(state, phase) -> None:
    """After it2's penalty fit, raise û by 50 nats everywhere: every policy's J in the new
    model falls far below its J in the previous one (a model step that lowers the bound)."""
    if phase.name == "it2/penalty":
        with torch.no_grad():
            state.penalty.net.body[-1].bias += 50.0
        state.kappa = 1.0


def test_a_model_step_that_lowers_the_bound_keeps_the_previous_agent_and_stops(tmp_path):
    config = tiny_config(outer=3)
    trainer = make_trainer(config, tmp_path)
    keeps_its_start(trainer.context)  # it2 re-plans nothing: the policy step is exactly 0
    seen = {}
    trainer.register_op(
        "post_evaluation",
        lambda state, phase: seen.setdefault(phase.name, state.agent_state()),
    )
    trainer.register_op("post_penalty_fit", lower_the_new_bound)
    results = trainer.train()
    mm = results["iterations"]["2"]["mm"]
    assert mm["policy_step"] == 0.0  # the policy half alone would accept...
    assert mm["model_step"] < -10 * mm["model_step_stderr"]  # ...but the bound fell
    assert mm["iteration_step"] == mm["model_step"] and mm["accepted"] is False
    # the kept agent is the previous one: its model, û, κ̃, β⁰ and policy
    before, after = seen["it1/evaluation"], seen["it2/evaluation"]
    for key in ("model", "penalty"):
        assert all(torch.equal(before[key][k], v) for k, v in after[key].items())
    assert after["kappa"] == before["kappa"] and torch.equal(
        before["prior_loc"], after["prior_loc"]
    )
    # so it acts exactly as before: bit-identical real returns and model errors
    its = results["iterations"]
    assert its["2"]["eval"]["per_task"] == its["1"]["eval"]["per_task"]
    assert its["2"]["return_error"]["real_return"] == its["1"]["return_error"]["real_return"]
    assert results["paired_difference"]["mean"] == 0.0
    # joint.stop=kept: iteration 3 never ran, and the summary says why
    assert "it3/planning" not in results["phases"] and "3" not in its
    assert results["stopped"]["after_iteration"] == 2 and results["joint_iteration"] == 2
    # a resume of the finished run skips the same phases and writes the same summary
    again = make_trainer(config, tmp_path)
    assert again.train()["stopped"] == results["stopped"]


def test_the_policy_test_takes_a_model_step_that_lowers_the_bound(tmp_path):
    config = tiny_config(outer=2)
    config.objective.mm_test = "policy"
    trainer = make_trainer(config, tmp_path)
    keeps_its_start(trainer.context)
    trainer.register_op("post_penalty_fit", lower_the_new_bound)
    mm = trainer.train()["iterations"]["2"]["mm"]
    assert mm["accepted"] is True and mm["model_step"] < 0
    assert trainer.state.kappa == 1.0  # the new (lowered) model stayed


def test_k_iterations_without_the_mm_step_run_to_the_end(tmp_path):
    config = tiny_config(outer=3)
    config.joint.iw_iterations = 1
    config.objective.accept_if_not_worse = False
    results = make_trainer(config, tmp_path).train()
    its = results["iterations"]
    assert all("eval" in its[k] and "mm" not in its[k] for k in ("1", "2", "3"))
    assert "stopped" not in results and results["joint_iteration"] == 3
    assert results["paired_difference"] == its["3"]["paired_difference"]
    assert its["2"]["paired_difference"]["stderr"] >= 0
