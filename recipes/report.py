"""Collects finished runs into ``results/<study>/<task>/`` and writes the results pages.

First it copies every finished run under ``<runs>`` into ``results/`` (without the per-epoch
learning curves), by *study*: the run directory ``<runs>/<kind>/<study>/<task>/seed<k>``
(``preset=paper``: ``paper``; a covariate-shift regime: ``shift_*``; an ablation:
``ablation_*``; any other folder the same way) goes to ``results/<study>/<task>/``, and one
that names no study, ``<runs>/<kind>/<task>/seed<k>``, to ``results/default/<task>/`` (the
oracle's, ``bounds``, to ``results/oracle/<task>/``, which every study without its own reads).
Kinds: ``joint`` (``results.json`` as ``joint_seed<k>.json``: two-stage = iteration 1, joint =
the one the run returned, paired on the same evaluation tasks), ``bounds``
(``bounds_seed<k>.json``, recipes/bounds.py) and ``policy_evaluation`` (Sect. V-A); each
offline-RL peer of a joint run (``recipes/baselines.py``, ``<run_dir>/peers/<algo>-<context>/``)
to ``results/<study>/<task>/peer-<algo>-<context>_seed<k>.json``, beside the run it pairs with.
Runs that later runs replace live in ``results/archive/<study>/<task>/``, each study with a
``README.md`` that says what they were; nothing collects into it.

Then it writes every page of ``reporting.pages.PAGES`` (docs/results.md and docs/results/*.md)
between its ``<!-- generated:begin NAME -->`` / ``<!-- generated:end NAME -->`` markers, from
``results/`` alone (runs recorded there earlier count even when their run directories are
gone): the tables, the front page's plots (``docs/figures/gap_closed.png``,
``planning_curves.png``), the plain model's error where the two-stage policy goes
(``two_stage_return_error.png``) and the paper's figures, copied from the seed-0 runs; and the
README's short results table between its ``<!-- results:begin/end -->`` markers (``--readme``;
by default only when ``--docs`` is the checkout's own docs/).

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
    joint_table,
    mm_cell,
    seed_row,
    seed_verdict,
)
from reporting.layout import REPO, oracle, recorded_runs, run_studies, shift_regimes
from reporting.numbers import fmt, mean_se, verdict
from reporting.pages import PAGES, Context
from reporting.peer_tables import collect_peers, peer_studies
from reporting.policy_tables import error_cut, policy_evaluation, policy_table
from reporting.readme_table import readme_table

__all__ = [
    "PAGES",
    "RETURN_ERROR_FIGURE",
    "collect",
    "collect_peers",
    "commit_cell",
    "copy_figures",
    "error_cut",
    "figures_of",
    "fmt",
    "iteration_table",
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
    "write_pages",
    "write_section",
]

BEGIN, END = "<!-- generated:begin {} -->", "<!-- generated:end {} -->"
README_BEGIN, README_END = "<!-- results:begin -->", "<!-- results:end -->"


def write_section(
    doc: Path, lines: list[str], begin: str, end: str, title: str = "Results"
) -> None:
    """Replaces the generated section of ``doc`` between ``begin`` and ``end`` (appends one
    if the markers are absent; a missing ``doc`` starts as ``# <title>``)."""
    text = doc.read_text() if doc.exists() else f"# {title}\n"
    block = "\n".join([begin, *lines, end])
    if begin in text and end in text:
        head, rest = text.split(begin, 1)
        text = head + block + rest.split(end, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(text)


def write_pages(results: Path, docs: Path) -> list[Path]:
    """Writes every generated block of every page of :data:`PAGES` under ``docs``."""
    ctx = Context(results=results, figures=docs / "figures")
    for name, page in PAGES.items():
        for block, make in page.blocks.items():
            lines = make(ctx)
            write_section(docs / name, lines, BEGIN.format(block), END.format(block), page.title)
    return [docs / name for name in PAGES]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--runs", type=Path, nargs="+", default=[REPO / "runs"], help="one or more runs folders"
    )
    parser.add_argument("--results", type=Path, default=REPO / "results")
    parser.add_argument("--docs", type=Path, default=REPO / "docs", help="the docs folder")
    parser.add_argument(
        "--readme",
        type=Path,
        default=None,
        help="where the short results table goes (default: the checkout's README.md when "
        "--docs is the checkout's docs/; otherwise none)",
    )
    args = parser.parse_args(argv)
    for runs in args.runs:
        if not runs.is_dir():
            raise SystemExit(f"--runs {runs}: not a directory")
    for runs in args.runs:
        collect(runs, args.results)
        collect_peers(runs, args.results, ["", *run_studies(runs / "joint")])
    figures = args.docs / "figures"
    copied = copy_figures(args.runs, figures, tuple(shift_regimes(args.results)))
    return_error_figure(args.results, figures)
    pages = write_pages(args.results, args.docs)
    readme = args.readme
    if readme is None and args.docs.resolve() == (REPO / "docs").resolve():
        readme = REPO / "README.md"
    if readme is not None:
        write_section(readme, readme_table(args.results), README_BEGIN, README_END)
    print("\n".join([*copied, *(f"wrote {p}" for p in pages)]))


if __name__ == "__main__":
    main()
