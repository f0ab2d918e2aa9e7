"""Runs every side-by-side benchmark and writes the combined table to benchmarks/results.json.

python -m benchmarks                # all of them (several minutes, one thread)
python -m benchmarks real_env sim_env
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

from benchmarks.common import setup, write_json

SUITES = {
    "real_env": "benchmarks.bench_real_env",
    "sim_env": "benchmarks.bench_sim_env",
    "sac": "benchmarks.bench_sac",
    "belief": "benchmarks.bench_belief",
}


def main(names: list[str]) -> dict:
    setup()
    unknown = sorted(set(names) - set(SUITES))
    if unknown:
        raise SystemExit(f"unknown benchmark(s) {unknown}; expected some of {sorted(SUITES)}")
    results = {}
    for name in names or list(SUITES):
        print(f"\n== {name} ==", flush=True)
        module = importlib.import_module(SUITES[name])
        results[name] = module.main([]) if _takes_argv(module) else module.main()
    write_json(results, Path(__file__).with_name("results.json"))
    return results


def _takes_argv(module) -> bool:
    """Scripts with an argparse ``main(argv)`` get an empty argv (their defaults)."""
    import inspect

    return "argv" in inspect.signature(module.main).parameters


if __name__ == "__main__":
    main(sys.argv[1:])
