"""The peers' tables: each offline-RL peer of ``recipes/baselines.py`` beside the random
policy, two-stage, joint and the oracle, paired with joint task by task, from
``results/<study>/<task>/peer-<algo>-<context>_seed<k>.json`` and the study's
``joint_seed<k>.json``."""

from __future__ import annotations

import math
from pathlib import Path

from reporting.layout import COLLECTED_TASKS, DEFAULT, ORACLE, recorded_runs, seed_dirs
from reporting.numbers import (
    fmt,
    joint_iteration,
    joint_return,
    mean_se,
    task_returns,
    two_stage_return,
    verdict,
)

__all__ = [
    "PEER_LEGEND",
    "PEER_PREFIX",
    "collect_peers",
    "peer_names",
    "peer_seed_table",
    "peer_studies",
    "peer_table",
]

PEER_PREFIX = "peer-"
"""A peer's results file is ``peer-<algo>-<context>_seed<k>.json``."""

PEER_LEGEND = [
    "Peers: model-free offline RL trained on each seed's own offline dataset (recipes/baselines.py),",
    "evaluated with the main job's evaluator on its 100 evaluation tasks; the return is the",
    "**last** evaluation, never the best. `-none`: the state alone; `-belief`: the state and the",
    "online belief of the run's model along the episode. Cells: mean ± s.e. across seeds.",
    "Joint − peer: paired on the same tasks per seed (joint better if the mean > 2 s.e., worse if",
    "< −2 s.e.), then mean ± s.e. of the per-seed means. Gap closed: (return − random) /",
    "(oracle − random), each seed against its own oracle where it has one, else the mean oracle.",
    "Minutes: a run's training and evaluations (one thread) on the CPU of its provenance.",
]


def collect_peers(runs: Path, out_results: Path, studies: list[str]) -> None:
    """Copies ``<runs>/joint[/<study>]/<task>/seed<k>/peers/<name>/results.json`` to
    ``<out_results>/<study>/<task>/peer-<name>_seed<k>.json`` (``""``: the default study)."""
    for study in studies:
        for task in COLLECTED_TASKS:
            for seed, path in seed_dirs(runs / "joint" / study / task):
                for source in sorted((path / "peers").glob("*/results.json")):
                    if source.parent.name == "model":
                        continue
                    dest = out_results / (study or DEFAULT) / task
                    dest.mkdir(parents=True, exist_ok=True)
                    name = f"{PEER_PREFIX}{source.parent.name}_seed{seed}.json"
                    (dest / name).write_text(source.read_text())


def peer_names(results: Path, study: str, task: str) -> list[str]:
    """The peers recorded for ``task`` in ``study``, TD3+BC, IQL, CQL, BC; none before belief."""
    names = {
        p.stem.rsplit("_seed", 1)[0] for p in (results / study / task).glob(f"{PEER_PREFIX}*.json")
    }
    order = {"td3bc": 0, "iql": 1, "cql": 2, "bc": 3}

    def key(name: str) -> tuple:
        algo, _, context = name[len(PEER_PREFIX) :].partition("-")
        return (order.get(algo, 9), context != "none", name)

    return sorted(names, key=key)


def _mean(values: list[float]) -> float:
    return sum(values) / len(values)


def _same_tasks(peer: dict, joint: dict) -> bool:
    """Whether the peer was evaluated on the joint run's tasks (the same random baseline)."""
    return peer["random"]["per_task"] == joint.get("bounds", {}).get("random", {}).get("per_task")


def _gap(value: float, random: float, top: float | None) -> float:
    return math.nan if top is None else (value - random) / (top - random)


def _oracles(results: Path, study: str, task: str) -> tuple[dict[int, float], float | None]:
    """Each seed's own oracle and the mean oracle."""
    roots = dict.fromkeys((results / study, results / ORACLE))
    for root in roots:
        own = {
            s: b["oracle"]["mean"] for s, b in recorded_runs(root, task, "bounds") if "oracle" in b
        }
        if own:
            return own, _mean(list(own.values()))
    return {}, None


def _cell(values: list[float], signed: bool = False) -> str:
    finite = [v for v in values if math.isfinite(v)]
    return fmt(*mean_se(finite), signed=signed) if finite else "—"


def _row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def peer_table(results: Path, study: str, task: str) -> list[str]:
    """One row per method on ``task``: seeds, return, joint − method, joint better / tie /
    worse, gap closed, minutes a run, budget."""
    joints = dict(recorded_runs(results / study, task, "joint"))
    names = peer_names(results, study, task)
    if not names:
        return []
    own, mean_oracle = _oracles(results, study, task)
    columns = ["method", "seeds", "return", "joint − method (paired)"]
    columns += ["joint better / tie / worse", "gap closed", "minutes a run", "budget"]
    lines = [_row(columns), "|" + "---|" * len(columns)]
    randoms = {s: _mean(r["bounds"]["random"]["per_task"]) for s, r in joints.items()}

    def gap(seed: int, value: float) -> float:
        return _gap(value, randoms[seed], own.get(seed, mean_oracle))

    def method_row(label: str, returns: dict[int, list[float]], paired_seeds, minutes, budget):
        """A method's row from its per-task returns by seed; paired with joint on
        ``paired_seeds`` (``None``: joint itself)."""
        cells = [label, str(len(returns)), _cell([_mean(v) for v in returns.values()])]
        if paired_seeds is None:
            cells += ["—", "—"]
        else:
            diffs = [paired_cell(joints[s], returns[s]) for s in paired_seeds]
            cells += [_cell([d[0] for d in diffs], signed=True), _tally(diffs)]
        seeds = returns if paired_seeds is None else paired_seeds
        cells.append(_cell([gap(s, _mean(returns[s])) for s in seeds]))
        return _row([*cells, minutes, budget])

    minutes = _minutes([r.get("total_seconds") for r in joints.values()])
    two_stage = {s: task_returns(r, "1") for s, r in joints.items()}
    lines.append(method_row("two-stage", two_stage, list(joints), minutes, "the main job"))
    joint = {s: task_returns(r, joint_iteration(r)) for s, r in joints.items()}
    lines.append(method_row("joint", joint, None, minutes, "the main job"))
    for name in names:
        runs = recorded_runs(results / study, task, name)
        returns = {s: p["last"]["per_task"] for s, p in runs}
        pairable = [s for s, p in runs if s in joints and _same_tasks(p, joints[s])]
        budget = runs[0][1]["provenance"]["config"]["peer"]["gradient_steps"]
        seconds = _minutes([p.get("train_seconds") for _, p in runs])
        label = f"`{name[len(PEER_PREFIX) :]}`"
        lines.append(method_row(label, returns, pairable, seconds, f"{budget:,} steps"))
    top = "—" if mean_oracle is None else f"{fmt(mean_oracle)} ({len(own)} seeds)"
    cpus = sorted(
        {_cpu(p) for name in names for _, p in recorded_runs(results / study, task, name)}
    )
    lines += [
        "",
        f"Random {_cell(list(randoms.values()))}; oracle {top}. Peers ran on: {'; '.join(cpus)}.",
    ]
    return lines


def _cpu(peer: dict) -> str:
    """The CPU a peer ran on, from its provenance (``—`` where it has none)."""
    machine = peer.get("provenance", {}).get("machine")
    if not machine:
        return "—"
    extensions = ", ".join(machine.get("cpu_extensions", []))
    return f"{machine['cpu']} ({extensions}), {machine.get('torch_threads', '?')} thread(s)"


def paired_cell(joint: dict, other: list[float]) -> tuple[float, float]:
    """Joint − ``other`` task by task on one seed: mean and s.e. over the tasks.

    Example:
        >>> run = {"iterations": {"1": {"eval": {"per_task": [0.0, 1.0]}},
        ...                       "2": {"eval": {"per_task": [1.0, 3.0]}}}, "joint_iteration": 2}
        >>> paired_cell(run, [0.0, 1.0])
        (1.5, 0.5)
    """
    mine = task_returns(joint, joint_iteration(joint))
    return mean_se([a - b for a, b in zip(mine, other, strict=True)])


def _tally(diffs: list[tuple[float, float]]) -> str:
    words = [verdict(m, s) for m, s in diffs]
    return " / ".join(str(words.count(w)) for w in ("joint better", "tie", "joint worse"))


def _minutes(seconds: list[float | None]) -> str:
    known = [s for s in seconds if s is not None]
    return f"{_mean(known) / 60:.1f}" if known else "—"


def peer_seed_table(results: Path, study: str, task: str) -> list[str]:
    """One row per seed: random, two-stage, joint, then each peer's return and joint − peer
    with its verdict."""
    joints = dict(recorded_runs(results / study, task, "joint"))
    names = peer_names(results, study, task)
    peers = {name: dict(recorded_runs(results / study, task, name)) for name in names}
    seeds = sorted(set(joints) | {s for runs in peers.values() for s in runs})
    columns = ["seed", "random", "two-stage", "joint"]
    columns += [f"`{n[len(PEER_PREFIX) :]}` (joint − it)" for n in names]
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for seed in seeds:
        joint = joints.get(seed)
        row = [str(seed)]
        if joint is None:
            row += ["—", "—", "—"]
        else:
            row += [
                fmt(_mean(joint["bounds"]["random"]["per_task"])),
                fmt(two_stage_return(joint)),
                fmt(joint_return(joint)),
            ]
        for name in names:
            peer = peers[name].get(seed)
            if peer is None:
                row.append("—")
                continue
            cell = fmt(_mean(peer["last"]["per_task"]))
            if joint is not None and _same_tasks(peer, joint):
                m, s = paired_cell(joint, peer["last"]["per_task"])
                cell += f" ({fmt(m, s, signed=True)}, {verdict(m, s)})"
            row.append(cell)
        lines.append("| " + " | ".join(row) + " |")
    return lines


def peer_studies(results: Path) -> list[str]:
    """A table and a per-seed table for every study and task with recorded peers."""
    lines = ["", *PEER_LEGEND]
    found = False
    studies = sorted(p.name for p in results.iterdir() if p.is_dir()) if results.is_dir() else []
    for study in studies:
        for task in COLLECTED_TASKS:
            table = peer_table(results, study, task)
            if not table:
                continue
            found = True
            lines += ["", f"### Peers on `task={task}`, study `{study}`", "", *table, ""]
            lines += peer_seed_table(results, study, task)
    if not found:
        lines += [
            "",
            "No peer has been recorded yet (`results/<study>/<task>/peer-*_seed<k>.json`).",
        ]
    return lines
