"""A TorchRL transform that keeps an online belief over the latent task from real transitions."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import Composite
from torchrl.envs import Transform

from iwvi.models.belief import BeliefUpdate, BeliefUpdater

__all__ = ["BeliefTransform"]


class BeliefTransform(Transform):
    """Adds the belief ``q_b(z)`` to an env's tensordicts and updates it at every step.

    At reset the belief is the updater's prior; after a step it is updated with the observed
    transition ``(s, a, s')`` by a :class:`~iwvi.models.belief.BeliefUpdate` (the one
    TensorDictModule that reads the transition and the belief and writes the next belief).
    With it, a policy planned in the simulation BAMDP runs unchanged in the real BAMDP (or any
    env with the same state layout).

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
        self.belief_update = BeliefUpdate(
            belief, state_key, action_key, unravel_key(("next", state_key)), belief_key
        )
        self.state_key, self.action_key, self.belief_key = state_key, action_key, belief_key

    @property
    def belief(self) -> BeliefUpdater:
        """The belief updater."""
        return self.belief_update.updater

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        tensordict_reset.set(self.belief_key, self.belief.init_state(tensordict_reset.batch_size))
        return tensordict_reset

    @torch.no_grad()
    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        # a shallow view (s, a, belief, next=next_tensordict): the module writes the next
        # belief into next_tensordict itself
        transition = tensordict.select(self.state_key, self.action_key, self.belief_key)
        transition.set("next", next_tensordict)
        self.belief_update(transition)
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        spec = self.belief.state_spec(observation_spec.shape).to(observation_spec.device)
        observation_spec[self.belief_key] = spec
        return observation_spec
