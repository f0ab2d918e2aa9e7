"""The setup shared by the belief measurements (``benchmarks/bench_belief.py``, the study
``studies/belief_accuracy.py``): decoders with a real latent, real-task rollouts, and the
brute-force belief at chosen steps."""

from __future__ import annotations

from collections.abc import Callable

import torch

from benchmarks.belief_reference import BruteForceBelief
from iwvi.data import collect_offline_dataset
from iwvi.models import GaussianDynamicsNet, gaussian_log_prob
from iwvi.tasks import TaskFamily

__all__ = ["Policy", "brute_force_at", "fit_latent_decoder", "random_policy", "rollout"]

Policy = Callable[[torch.Tensor, torch.Generator], torch.Tensor]


def fit_latent_decoder(
    family: TaskFamily,
    num_tasks: int = 100,
    num_transitions: int = 200,
    steps: int = 400,
    hidden: int | None = None,
    z_noise: float = 0.1,
    seed: int = 0,
) -> tuple[GaussianDynamicsNet, Callable[[torch.Tensor], torch.Tensor]]:
    """A decoder fitted with ``z`` = the standardised true task parameters, and that map.

    Offline data as the paper's Sect. V (uniform-random policy). Full-batch Adam: the mean by least
    squares and the log-variance by likelihood given the (detached) mean, which avoids the
    heteroscedastic fit giving up on hard transitions. Each step perturbs every task's ``z``
    by ``N(0, z_noise²)``, as a VAE's reparameterised samples would, so that the decoder is
    smooth in ``z`` between the training tasks.
    """
    data = collect_offline_dataset(family, num_tasks, num_transitions, seed=seed)
    params = data["task_params"][:, 0]
    p_loc, p_scale = params.mean(0), params.std(0)

    def standardise(p: torch.Tensor) -> torch.Tensor:
        return (p - p_loc) / p_scale

    state, action = data["observation"], data["action"]
    delta = data["next", "observation"] - state
    z = standardise(params).unsqueeze(1).expand(-1, num_transitions, -1)
    hidden = hidden or (48 if family.param_dim == 1 else 64)
    torch.manual_seed(seed)
    net = GaussianDynamicsNet(family.state_dim, family.action_dim, family.param_dim, hidden)
    net.input_norm.fit(torch.cat((state, action), -1))
    state, action = (x.reshape(-1, x.shape[-1]) for x in (state, action))
    target = delta.reshape(-1, delta.shape[-1])
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    for _ in range(steps):
        noisy_z = z + z_noise * torch.randn(num_tasks, 1, z.shape[-1])
        loc, log_var = net(state, action, noisy_z.reshape(-1, z.shape[-1]))
        loss = (loc - target).square().sum(-1).mean()
        loss = loss - gaussian_log_prob(target, loc.detach(), log_var).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        schedule.step()
    return net.requires_grad_(False), standardise


def random_policy(family: TaskFamily) -> Policy:
    def policy(state: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        u = torch.rand(*state.shape[:-1], family.action_dim, generator=generator)
        return family.action_low + (family.action_high - family.action_low) * u

    return policy


def rollout(
    family: TaskFamily, params: torch.Tensor, policy: Policy, steps: int, seed: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """States ``[E, steps + 1, s]`` and clipped actions ``[E, steps, a]`` in the real tasks."""
    generator = torch.Generator().manual_seed(seed)
    state = family.sample_initial_state(params.shape[:1], generator)
    states, actions = [state], []
    for _ in range(steps):
        action = family.clip_action(policy(state, generator))
        state = family.step(state, action, params)
        states.append(state)
        actions.append(action)
    return torch.stack(states, 1), torch.stack(actions, 1)


def brute_force_at(bf: BruteForceBelief, states, actions, checkpoints: list[int]):
    """The brute-force belief after ``t`` transitions for each ``t`` in ``checkpoints``."""
    locs, log_vars = [], []
    for t in checkpoints:
        belief = bf.init_state(states.shape[0])
        history = belief["history"]
        history["state"][:, : t - 1] = states[:, : t - 1]
        history["action"][:, : t - 1] = actions[:, : t - 1]
        history["delta"][:, : t - 1] = states[:, 1:t] - states[:, : t - 1]
        belief["count"].fill_(t - 1)
        belief = bf.update(belief, states[:, t - 1], actions[:, t - 1], states[:, t])
        locs.append(belief["loc"])
        log_vars.append(belief["log_var"])
    return torch.stack(locs, 1), torch.stack(log_vars, 1)
