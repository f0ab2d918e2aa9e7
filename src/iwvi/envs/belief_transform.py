"""A TorchRL transform that keeps an online belief over the latent task from real transitions."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite
from torchrl.envs import Transform

from iwvi.models.belief import BeliefUpdater

__all__ = ["BeliefTransform"]


class BeliefTransform(Transform):
    """Adds the belief ``q_b(z)`` to an env's tensordicts and updates it at every step.

    At reset the belief is the updater's prior; after a step it is updated with the observed
    transition ``(s, a, s')``. With it, a policy planned in the simulation BAMDP runs
    unchanged in the real BAMDP (or any env with the same state layout).

    Args:
        belief: a belief updater (``init_state``/``update``/``state_spec``).
        state_key: key of ``s``.
        action_key: key of ``a``.
        belief_key: where the belief sub-tensordict lives.

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from iwvi.models import BAMDPModel
        >>> from iwvi.models.belief import GridBelief
        >>> from iwvi.tasks import TaskFamilyEnv, ViscousPendulum
        >>> model = BAMDPModel(2, 1)
        >>> belief = GridBelief(model.decoder, torch.zeros(1), torch.zeros(1), grid_size=16)
        >>> env = TransformedEnv(TaskFamilyEnv(ViscousPendulum(), [3]), BeliefTransform(belief))
        >>> env.rollout(4)["next", "belief", "loc"].shape
        torch.Size([3, 4, 1])
    """

    def __init__(
        self,
        belief: BeliefUpdater,
        state_key: NestedKey = "observation",
        action_key: NestedKey = "action",
        belief_key: NestedKey = "belief",
    ) -> None:
        super().__init__(in_keys=[], out_keys=[belief_key])
        self.belief = belief
        self.state_key, self.action_key, self.belief_key = state_key, action_key, belief_key

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        tensordict_reset.set(self.belief_key, self.belief.init_state(tensordict_reset.batch_size))
        return tensordict_reset

    @torch.no_grad()
    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        belief = self.belief.update(
            tensordict.get(self.belief_key),
            tensordict.get(self.state_key),
            tensordict.get(self.action_key),
            next_tensordict.get(self.state_key),
        )
        next_tensordict.set(self.belief_key, belief)
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        spec = self.belief.state_spec(observation_spec.shape).to(observation_spec.device)
        observation_spec[self.belief_key] = spec
        return observation_spec
