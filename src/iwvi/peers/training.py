"""A peer's training loop: minibatches drawn uniformly from the transitions, one gradient
step each, an evaluation every ``eval_every`` steps, a checkpoint after each evaluation.

The result is the **last** evaluation (never the best), with the whole history of
evaluations beside it, so a curve that rises and falls reads as it is.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tqdm.auto import tqdm

from iwvi.config.peer import PeerConfig
from iwvi.evaluation.real import EvalResult
from iwvi.peers.learners import PeerLearner
from iwvi.planning.progress import load_rng_state, rng_state

__all__ = ["train_peer"]

LOG_EVERY = 1_000
"""Gradient steps between the logged means of the losses."""


def train_peer(
    learner: PeerLearner,
    transitions: TensorDictBase,
    evaluate: Callable[[TensorDictModuleBase], EvalResult],
    config: PeerConfig,
    seed: int,
    log_scalar: Callable[[str, float, int], None] | None = None,
    checkpoint: Callable[[dict[str, Any]], None] | None = None,
    resume: dict[str, Any] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Trains ``learner`` for ``config.gradient_steps`` steps on ``transitions``.

    Args:
        learner: the peer (its networks, loss and optimisers).
        transitions: ``[n]`` transitions (:func:`~iwvi.peers.data.peer_transitions`).
        evaluate: ``evaluate(actor) -> EvalResult`` on the run's evaluation tasks.
        config: the budget, the evaluation interval and the batch size.
        seed: seeds the minibatch draws and the losses' own sampling.
        log_scalar: ``log_scalar(name, value, step)`` for the losses and the evaluations.
        checkpoint: called with the resumable state after every evaluation.
        resume: a state passed to ``checkpoint`` by an earlier, interrupted call; the run
            goes on from its step with the same random numbers as an uninterrupted one.
        progress: a tqdm bar over the gradient steps.

    Returns:
        ``{"last": {...}, "history": [...], "gradient_steps": ..., "train_seconds": ...}``:
        the last evaluation's summary (with per-task returns, the tasks' parameters and its
        step) and every
        evaluation's step, mean, standard error and elapsed seconds.
    """
    generator = torch.Generator(device=transitions.device).manual_seed(seed)
    torch.manual_seed(seed + 1)
    step, history, seconds, last = 0, [], 0.0, None
    if resume is not None:
        learner.load_state_dict(resume["learner"])
        generator.set_state(resume["generator"])
        load_rng_state(resume["rng"], generator.device)
        step, history, seconds, last = (
            resume["step"],
            resume["history"],
            resume["seconds"],
            resume["last"],
        )
    total, size = config.gradient_steps, transitions.batch_size[0]
    sums: dict[str, torch.Tensor] = {}
    start = time.perf_counter() - seconds
    bar = tqdm(total=total, initial=step, desc="peer", disable=not progress, leave=False)
    while step < total:
        step += 1
        index = torch.randint(
            size, (config.batch_size,), generator=generator, device=generator.device
        )
        losses = learner.update(transitions[index], step)
        for name, value in losses.items():
            sums[name] = sums.get(name, 0.0) + value
        if step % LOG_EVERY == 0 and log_scalar is not None:
            for name, value in sums.items():  # one host sync per LOG_EVERY steps
                log_scalar(f"peer/{name}", float(value) / LOG_EVERY, step)
            sums.clear()
        bar.update()
        if step % config.eval_every == 0 or step == total:
            result = evaluate(learner.nets.actor)
            elapsed = time.perf_counter() - start
            record = {"step": step, "mean": result.mean, "stderr": result.stderr}
            history.append({**record, "seconds": round(elapsed, 2)})
            last = {**result.summary(), "step": step}
            last["task_params"] = result.task_params.tolist()
            bar.set_postfix(ret=f"{result.mean:.2f}")
            if log_scalar is not None:
                log_scalar("peer/eval_return", result.mean, step)
            if checkpoint is not None:
                checkpoint(
                    {
                        "learner": learner.state_dict(),
                        "generator": generator.get_state(),
                        "rng": rng_state(generator.device),
                        "step": step,
                        "history": history,
                        "seconds": elapsed,
                        "last": last,
                    }
                )
    bar.close()
    return {
        "last": last,
        "history": history,
        "gradient_steps": total,
        "train_seconds": round(time.perf_counter() - start, 2),
    }
