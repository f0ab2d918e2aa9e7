"""The documentation's examples run (every ```python block of docs/tutorials/*.md) and the
site builds strict.

Each page's blocks run in order in one namespace (a page is one script read top to bottom),
in a fresh working directory, so the files a tutorial writes land in ``tmp_path``. The
tutorials keep their budgets tiny (the module takes about 15 s on one idle core); they are
marked slow because one of them runs the trainer end to end. Docstring
examples in ``src/`` run separately through ``--doctest-modules``.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from conftest import REPO

DOCS = REPO / "docs"
TUTORIALS = sorted((DOCS / "tutorials").glob("*.md"))
_BLOCK = re.compile(r"^```python\n(.*?)^```$", re.MULTILINE | re.DOTALL)


def python_blocks(page: Path) -> list[tuple[int, str]]:
    """``(line number, code)`` of every fenced python block of a markdown page."""
    text = page.read_text()
    return [(text.count("\n", 0, m.start()) + 2, m.group(1)) for m in _BLOCK.finditer(text)]


def test_every_tutorial_has_examples():
    assert TUTORIALS, "docs/tutorials/ has no pages"
    for page in TUTORIALS:
        assert python_blocks(page), f"{page.name} has no ```python block"


@pytest.mark.slow
@pytest.mark.parametrize("page", TUTORIALS, ids=lambda p: p.stem)
def test_tutorial_runs(page, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("WANDB_MODE", "disabled")  # no wandb process in the test suite
    namespace = {"__name__": "__main__"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # third-party deprecation noise is not the docs' fault
        for line, code in python_blocks(page):
            # padded so that a traceback's line numbers are the markdown file's
            compiled = compile("\n" * (line - 1) + code, str(page), "exec")
            exec(compiled, namespace)


def test_nav_pages_exist():
    """Every page named in mkdocs.yml's nav is in docs/ (mkdocs --strict checks this too)."""
    nav = re.findall(r":\s*([\w/.-]+\.md)\s*$", (REPO / "mkdocs.yml").read_text(), re.MULTILINE)
    assert nav
    missing = [name for name in nav if not (DOCS / name).is_file()]
    assert not missing, f"mkdocs.yml names pages that do not exist: {missing}"


def test_readme_quickstart_matches_getting_started():
    """The getting-started page shows the README's two Quickstart commands."""
    readme = (REPO / "README.md").read_text()
    fenced = re.findall(r"^```\w*\n(.*?)^```$", readme, re.MULTILINE | re.DOTALL)
    commands = [line.split("#")[0].strip() for line in fenced[-1].splitlines() if line.strip()]
    page = (DOCS / "getting-started.md").read_text()
    for command in commands:
        assert command in page, f"getting-started.md lacks the Quickstart command {command!r}"
    assert os.path.isfile(REPO / "Makefile")


def test_every_module_is_in_the_api_reference():
    """A new module of src/iwvi must get a ``::: iwvi.x.y`` entry in docs/reference/."""
    src = REPO / "src"
    modules = {
        ".".join(path.relative_to(src).with_suffix("").parts)
        for path in (src / "iwvi").rglob("*.py")
        if path.name != "__init__.py" and not path.name.startswith("_")
    }
    text = "\n".join(p.read_text() for p in (DOCS / "reference").glob("*.md"))
    documented = set(re.findall(r"^::: (iwvi[\w.]*)", text, flags=re.M))
    assert sorted(modules - documented) == []


@pytest.mark.slow
def test_the_docs_build_strict(tmp_path):
    """``mkdocs build --strict`` (what ``make docs`` runs): no broken link, anchor or reference."""
    mkdocs = Path(sys.executable).parent / "mkdocs"
    if not mkdocs.exists():
        pytest.skip("the docs extra is not installed (make docs installs it)")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    done = subprocess.run(
        [str(mkdocs), "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-4000:]
