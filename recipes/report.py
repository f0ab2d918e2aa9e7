"""Collects finished runs into results/ and the generated tables of docs/results.md.

First it copies every finished run under ``<runs>`` into ``results/`` (without the per-epoch
learning curves), by *study*: ``default`` (``preset=default``: run_dir
``runs/<name>/<task>/seed<k>``), ``paper`` (``preset=paper``: ``runs/<name>/paper/<task>/seed<k>``)
or a covariate-shift regime ``shift_*`` (``recipes/config/shift/``):
``<runs>/joint[/<study>]/<task>/seed<k>/results.json`` (two-stage = iteration 1, joint = the
last, paired on the same evaluation tasks) to ``results/<study>/<task>/joint_seed<k>.json``;
``<runs>/bounds[/paper]/<task>/seed<k>/bounds.json`` (the oracle, recipes/bounds.py) to
``results[/paper]/<task>/bounds_seed<k>.json`` (a study without its own uses ``results/<task>``'s);
``<runs>/policy_evaluation[/<study>]/pendulum/seed<k>`` (Sect. V-A) to
``results/<study>/pendulum/policy_evaluation_seed<k>.json``; each offline-RL peer of a run
(``recipes/baselines.py``, ``<run_dir>/peers/<algo>-<context>/results.json``) to
``results/<study>/<task>/peer-<algo>-<context>_seed<k>.json``, beside the run it pairs with. The runs in
``results/superseded/<task>/`` were made before the monotone MM loop; they are reported last.

The tables are made from ``results/`` (runs recorded there earlier count even when their run
directories are gone). It copies the paper's figures from the seed-0 runs to ``docs/figures/``,
draws the plain model's error where the two-stage policy goes (every study, from ``results/``)
as ``docs/figures/two_stage_return_error.png`` and rewrites docs/results.md between the
``<!-- generated:begin/end -->`` markers, and the README's short results table between its
``<!-- results:begin/end -->`` markers (``--readme``; by default only when ``--doc`` is the
checkout's own docs/results.md).

    python recipes/report.py                # from ./runs
    python recipes/report.py --runs /elsewhere/runs
    python recipes/report.py --runs runs /other/checkout/runs    # runs in several folders
"""

from __future__ import annotations

import argparse
from pathlib import Path

from reporting.collect import collect
from reporting.figures import (
    RETURN_ERROR_FIGURE,
    copy_figures,
    figures_of,
    return_error_figure,
    return_error_panel,
)
from reporting.joint_tables import (
    commit_cell,
    iteration_table,
    joint_studies,
    joint_table,
    mm_cell,
    seed_row,
    seed_verdict,
)
from reporting.layout import REPO, oracle, recorded_runs, shift_regimes
from reporting.numbers import fmt, mean_se, verdict
from reporting.peer_tables import collect_peers, peer_studies
from reporting.policy_tables import error_cut, policy_evaluation, policy_table
from reporting.readme_table import readme_table

__all__ = [
    "RETURN_ERROR_FIGURE",
    "collect",
    "collect_peers",
    "commit_cell",
    "copy_figures",
    "error_cut",
    "figures_of",
    "fmt",
    "iteration_table",
    "joint_studies",
    "joint_table",
    "main",
    "mean_se",
    "mm_cell",
    "oracle",
    "peer_studies",
    "policy_evaluation",
    "policy_table",
    "readme_table",
    "recorded_runs",
    "return_error_figure",
    "return_error_panel",
    "seed_row",
    "seed_verdict",
    "verdict",
    "write_section",
]

BEGIN, END = "<!-- generated:begin -->", "<!-- generated:end -->"
README_BEGIN, README_END = "<!-- results:begin -->", "<!-- results:end -->"


def write_section(doc: Path, lines: list[str], begin: str = BEGIN, end: str = END) -> None:
    """Replaces the generated section of ``doc`` between ``begin`` and ``end`` (appends one
    if the markers are absent)."""
    text = doc.read_text() if doc.exists() else "# Results\n"
    block = "\n".join([begin, *lines, end])
    if begin in text and end in text:
        head, rest = text.split(begin, 1)
        text = head + block + rest.split(end, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    doc.write_text(text)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--runs", type=Path, nargs="+", default=[REPO / "runs"], help="one or more runs folders"
    )
    parser.add_argument("--results", type=Path, default=REPO / "results")
    parser.add_argument("--doc", type=Path, default=REPO / "docs" / "results.md")
    parser.add_argument(
        "--readme",
        type=Path,
        default=None,
        help="where the short results table goes (default: the checkout's README.md when "
        "--doc is the checkout's docs/results.md; otherwise none)",
    )
    args = parser.parse_args(argv)
    for runs in args.runs:
        if not runs.is_dir():
            raise SystemExit(f"--runs {runs}: not a directory")
    for runs in args.runs:
        collect(runs, args.results)
        collect_peers(runs, args.results, ["", "paper", *shift_regimes(runs / "joint")])
    lines = joint_studies(args.results)
    lines += peer_studies(args.results)
    lines += policy_evaluation(args.results)
    recorded = tuple(shift_regimes(args.results))
    lines += copy_figures(args.runs, args.doc.parent / "figures", recorded)
    lines += return_error_figure(args.results, args.doc.parent / "figures")
    write_section(args.doc, lines)
    readme = args.readme
    if readme is None and args.doc.resolve() == (REPO / "docs" / "results.md").resolve():
        readme = REPO / "README.md"
    if readme is not None:
        write_section(readme, readme_table(args.results), README_BEGIN, README_END)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
