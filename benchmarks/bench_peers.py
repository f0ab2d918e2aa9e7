"""Offline-RL peers: one gradient step of each peer in fp32 against the same step under
bfloat16 autocast (``peer.bf16``), on HalfCheetah-sized transitions.

Networks 256×256, batch 256 (``PeerConfig`` defaults), 17 state dims and 6 action dims,
20,000 transitions drawn uniformly as the training loop draws them. Blocks of steps are
interleaved between the two ways and the best block of each is kept (the machine is shared;
the best block is the least disturbed). The ratio is fp32 time / bf16 time: above 1, bf16 is
faster. On a CPU without native bf16 the autocast runs emulated and the ratio falls below 1,
which is why ``peer.bf16`` defaults to ``iwvi.planning.native_bf16()``.

    python -m benchmarks.bench_peers [--steps 20] [--blocks 3] [--algos td3bc,iql,cql,bc]
"""

from __future__ import annotations

import argparse
import time

import torch
from tensordict import TensorDict
from torchrl.data import Bounded

from benchmarks.common import comparison_row, print_table, setup
from iwvi.config import PEER_ALGOS, PeerConfig
from iwvi.peers import PeerLearner, make_peer_nets

STATE_DIM, ACTION_DIM, SIZE = 17, 6, 20_000


def transitions(generator: torch.Generator) -> TensorDict:
    def rand(*shape):
        return torch.randn(*shape, generator=generator)

    flat = TensorDict(
        {
            "observation": rand(SIZE, STATE_DIM),
            "action": torch.rand(SIZE, ACTION_DIM, generator=generator) * 2 - 1,
            ("next", "observation"): rand(SIZE, STATE_DIM),
            ("next", "reward"): rand(SIZE, 1),
            ("next", "done"): torch.zeros(SIZE, 1, dtype=torch.bool),
            ("next", "terminated"): torch.zeros(SIZE, 1, dtype=torch.bool),
        },
        batch_size=[SIZE],
    )
    return flat


def step_seconds(learner: PeerLearner, data: TensorDict, steps: int, first: int) -> float:
    """Seconds per gradient step over ``steps`` steps (minibatch draw included)."""
    generator = torch.Generator().manual_seed(first)
    start = time.perf_counter()
    for step in range(first, first + steps):
        index = torch.randint(len(data), (PeerConfig().batch_size,), generator=generator)
        learner.update(data[index], step)
    return (time.perf_counter() - start) / steps


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--blocks", type=int, default=3)
    parser.add_argument("--algos", default=",".join(PEER_ALGOS))
    args = parser.parse_args(argv)
    setup()
    data = transitions(torch.Generator().manual_seed(0))
    spec = Bounded(-1.0, 1.0, shape=(ACTION_DIM,))
    rows = []
    for algo in args.algos.split(","):
        learners = {}
        for bf16 in (False, True):
            torch.manual_seed(0)
            nets = make_peer_nets(algo, ["observation"], data["observation"], spec)
            learners[bf16] = PeerLearner(algo, nets, spec, PeerConfig(), 0.99, bf16=bf16)
            step_seconds(learners[bf16], data, 3, first=1)  # warm-up
        best = {False: float("inf"), True: float("inf")}
        for block in range(args.blocks):
            for bf16, learner in learners.items():
                first = 4 + block * args.steps
                best[bf16] = min(best[bf16], step_seconds(learner, data, args.steps, first))
        rows.append(
            comparison_row(
                f"{algo} gradient step, bf16 autocast (ms)",
                1e3 * best[True],
                1e3 * best[False],
                "the same step in fp32",
                ratio=best[False] / best[True],
            )
        )
    print_table(rows, ["figure", "ours", "baseline", "ratio", "baseline_is"])
    return rows


if __name__ == "__main__":
    main()
