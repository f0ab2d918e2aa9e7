"""Any :class:`~iwvi.planning.Planner` runs the joint program: the phases use the protocol's
members only (a planner of this file's own, a random search over linear policies, does)."""

import torch
from tensordict.nn import TensorDictModule

from conftest import tiny_config
from iwvi.data import collect_offline_dataset
from iwvi.planning import Planner, SACConfig, SACPlanner
from iwvi.tasks import TaskFamilyEnv, make_family
from iwvi.trainers import RunContext, Trainer, make_run_state, programs
from iwvi.trainers.context import POLICY_OBS_KEYS


class LinearController(torch.nn.Module):
    """``a = high · tanh(W x)`` on the concatenated observation (s, μ_b, log σ²_b)."""

    def __init__(self, weight: torch.Tensor, high: torch.Tensor) -> None:
        super().__init__()
        self.weight, self.high = weight, high

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.high * torch.tanh(torch.cat(inputs, -1) @ self.weight.T)


def linear_policy(weight: torch.Tensor, high: torch.Tensor) -> TensorDictModule:
    return TensorDictModule(LinearController(weight, high), list(POLICY_OBS_KEYS), ["action"])


class RandomSearch:
    """Tries ``tries`` random perturbations of its linear policy and keeps the best by the
    simulated return of one episode per env: no critics, no replay, no gradients."""

    def __init__(self, env, start: torch.Tensor | None, seed: int, tries: int = 3) -> None:
        self.env, self.tries, self.transitions = env, tries, 0
        self.generator = torch.Generator().manual_seed(seed)
        obs_dim = sum(env.observation_spec[key].shape[-1] for key in POLICY_OBS_KEYS)
        self.high = env.action_spec_unbatched.space.high
        self.weight = start if start is not None else torch.zeros(self.high.numel(), obs_dim)

    @property
    def policy(self) -> TensorDictModule:
        return linear_policy(self.weight, self.high)

    def simulated_return(self, weight: torch.Tensor) -> float:
        rollout = self.env.rollout(20, linear_policy(weight, self.high), break_when_any_done=False)
        self.transitions += rollout.numel()
        return float(rollout["next", "reward"].sum(-2).mean())

    def train(self, progress=True, *, checkpoint=None, checkpoint_every=0) -> dict[str, float]:
        best = self.simulated_return(self.weight)
        for _ in range(self.tries):
            noise = torch.randn(self.weight.shape, generator=self.generator)
            candidate = self.weight + 0.5 * noise
            value = self.simulated_return(candidate)
            if value > best:
                self.weight, best = candidate, value
        return {"transitions": self.transitions, "simulated_return": best}

    def warm_start_state(self) -> dict:
        return {"weight": self.weight.clone()}

    def load_phase_state(self, state) -> None:
        raise NotImplementedError("a random search is short: it restarts with its phase")

    def report(self) -> dict:
        return {"phase": {"tries": self.tries}}


def test_sac_and_the_random_search_are_planners():
    env = TaskFamilyEnv(make_family("pendulum"), batch_size=[2])
    assert isinstance(SACPlanner(env, SACConfig(hidden=(8,))), Planner)
    assert not isinstance(object(), Planner)


def test_the_joint_program_runs_with_a_planner_of_its_own(tmp_path):
    config = tiny_config(outer=2)
    family = make_family(config.task)
    data = collect_offline_dataset(family, config.data.num_tasks, config.data.num_transitions)
    state = make_run_state(config, family, data)
    context = RunContext(config, family)

    def planner(state, init, seed, prefix="sac"):
        env = context.simulation_env(state, 4)
        return RandomSearch(env, None if init is None else init["weight"], seed)

    def actor(state):
        return linear_policy(state.policy_state["weight"], family.action_high)

    context.planner, context.actor = planner, actor
    trainer = Trainer(programs.joint(config), state, context, tmp_path)
    trainer.register_op("post_planning", lambda s, phase: planned.append(s.policy_state))
    planned: list = []
    results = trainer.train()
    assert all(isinstance(p["weight"], torch.Tensor) for p in planned) and len(planned) == 2
    assert {"two_stage_return", "joint_return", "paired_difference"} <= results.keys()
    assert results["phases"]["it1/planning"]["tries"] == 3
    assert "bf16" not in results["phases"]["it1/planning"]  # a SAC entry, not this planner's
    mm = results["iterations"]["2"]["mm"]
    assert {"model_step", "policy_step", "iteration_step", "accepted"} <= mm.keys()
    assert set(state.policy_state) == {"weight"}
