"""The error signal's calibration on the offline data (docs/concepts.md, "A model that knows
where it is wrong"): its scale in û's units, and the cut-off's threshold and reward."""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

from iwvi.envs import prefix_beliefs
from iwvi.trainers.context import RunContext
from iwvi.trainers.state import RunState

__all__ = ["calibrate_signal", "spread", "step_inputs"]

SPREAD_QUANTILES = (0.5, 0.99)
"""The quantiles whose distance measures a signal's spread on the data."""


def spread(values: torch.Tensor) -> float:
    """The 99th percentile minus the median of ``values``.

    Example:
        >>> spread(torch.arange(101.0))
        49.0
    """
    low, high = torch.quantile(values.flatten().float(), torch.tensor(SPREAD_QUANTILES))
    return float(high - low)


def step_inputs(state: RunState, context: RunContext, data: TensorDictBase) -> TensorDict:
    """``[M, N]`` offline transitions of the run's tasks (rows of ``state.task_loc``, in the
    order of ``state.data``) as the simulation's steps: ``(s, a)``, ``z = μ_m``, the task's
    encoding and, with ``penalty.conditioning="belief"``, the belief of the episode's prefix."""
    first = 0 if data.batch_size[0] == state.data.batch_size[0] else state.num_validation
    loc = state.task_loc[first : first + data.batch_size[0]]
    log_var = state.task_log_var[first : first + data.batch_size[0]]
    steps = TensorDict(
        observation=data["observation"],
        action=data["action"],
        z=loc.unsqueeze(1).expand(*data.batch_size, -1),
        task_loc=loc.unsqueeze(1).expand(*data.batch_size, -1),
        task_log_var=log_var.unsqueeze(1).expand(*data.batch_size, -1),
        batch_size=data.batch_size,
    )
    if context.config.penalty.conditioning == "belief":
        steps.update(prefix_beliefs(context.belief(state), data).exclude("next"))
    return steps


@torch.no_grad()
def calibrate_signal(state: RunState, context: RunContext) -> dict[str, float] | None:
    """Writes ``state.signal_calibration`` for ``penalty.signal`` and
    ``penalty.cutoff_quantile`` (``None`` for û without a cut-off):

    - ``scale`` (not for û): the decoder's true NLL's spread over the signal's spread
      (:func:`spread`) on the validation tasks, so that κ̃ · scale · signal is paid in the
      units of κ̃ · û;
    - ``threshold``: the ``cutoff_quantile`` of the signal on the training tasks' offline
      transitions; ``floor``: their lowest known reward / (1 − γ), what a cut step pays.
    """
    config, family = context.config.penalty, context.family
    if config.signal == "u_hat" and config.cutoff_quantile is None:
        state.signal_calibration = None
        return None
    signal = context.error_signal(state)
    key = signal.out_keys[0]
    calibration: dict[str, float] = {}
    if config.signal != "u_hat":
        valid = state.valid_data
        inputs = step_inputs(state, context, valid)
        state_, action, delta = state.model.transitions(valid)
        nll = -state.model.decoder.log_prob(state_, action, inputs["z"], delta)
        signal_spread = spread(signal(inputs)[key])
        if not signal_spread > 0:
            raise ValueError(
                f"penalty.signal={config.signal!r} does not vary on the validation tasks "
                "(spread 0): its scale cannot be matched to the NLL; expected an ensemble whose "
                "members differ (model.ensemble >= 2, fitted)"
            )
        calibration["scale"] = spread(nll) / signal_spread
    if config.cutoff_quantile is not None:
        train = state.train_data
        values = signal(step_inputs(state, context, train))[key].flatten().float()
        calibration["threshold"] = float(torch.quantile(values, config.cutoff_quantile))
        reward = family.transition_reward(
            train["observation"], train["action"], train["next", "observation"]
        )
        calibration["floor"] = float(reward.min()) / (1 - context.config.gamma)
    state.signal_calibration = calibration
    return calibration
