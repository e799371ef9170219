"""The documentation site (mkdocs.yml, docs/): every tutorial's code runs, and the site builds with no warning.

A tutorial is a page of docs/tutorials/ (its index aside); its runnable code is every fenced ``python``
block, run in order in one namespace, in a fresh Python process whose working folder is a temporary
one (a tutorial may write files there). Code that is shown but not run is fenced as ``bash``, ``toml``
or ``text``. Tracebacks name the page and its line. The build is ``mkdocs build --strict`` into a
temporary folder: any warning (a broken link, a docstring griffe cannot parse, an unresolved
cross-reference) fails it.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
TUTORIALS = sorted(p for p in (DOCS / "tutorials").glob("*.md") if p.name != "index.md")
FENCE = re.compile(r"^```(?P<lang>[\w-]*)[^\n]*\n(?P<body>.*?)^```\s*$", re.MULTILINE | re.DOTALL)
PAGE_LIMIT_S = 900
"""Hang guard of one tutorial's code [s] (wall clock; generous: the verdict never depends on the machine's load)."""
BUILD_LIMIT_S = 900
"""Hang guard of the site's build [s] (wall clock; generous: the verdict never depends on the machine's load)."""
ENV = {**os.environ, "MPLBACKEND": "Agg", "NO_MKDOCS_2_WARNING": "1", "PYTHONPATH": str(ROOT)}

RUNNER = """
import json, sys
ns = {"__name__": "__main__"}
for path, line, src in json.load(open(sys.argv[1], encoding="utf-8")):
    exec(compile("\\n" * line + src, path, "exec"), ns)   # padded: tracebacks give the page's own line
"""


def blocks(page: Path, lang: str) -> list[tuple[int, str]]:
    """(line before the block's first line, code) of each fenced block of ``lang`` in ``page``."""
    text = page.read_text(encoding="utf-8")
    return [(text.count("\n", 0, m.start("body")), m.group("body")) for m in FENCE.finditer(text)
            if m.group("lang") == lang]


def test_every_tutorial_has_code_and_is_in_the_nav():
    nav = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    assert len(TUTORIALS) >= 5
    for page in TUTORIALS:
        assert blocks(page, "python"), f"{page.name} has no python block to run"
        assert f"tutorials/{page.name}" in nav, f"{page.name} is not in the nav of mkdocs.yml"


def test_getting_started_gives_the_readmes_commands_verbatim():
    readme = blocks(ROOT / "README.md", "bash")
    page = blocks(DOCS / "getting-started.md", "bash")
    assert len(readme) >= 2
    assert [b for _, b in readme[:2]] == [b for _, b in page[:2]]


def test_ci_runs_the_readmes_test_command():
    """The README's second command (the tests, with their set-up) is what .ci/run runs, word for word."""
    command = blocks(ROOT / "README.md", "bash")[1][1].strip()
    assert "\n" not in command, "the README's test command is one line"
    ci = [line.strip() for line in (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()]
    assert any(line == command or line.startswith(command + " ") for line in ci), command


@pytest.mark.parametrize("page", TUTORIALS, ids=[p.stem for p in TUTORIALS])
def test_tutorial_code_runs(page, tmp_path):
    rel = page.relative_to(ROOT).as_posix()
    (tmp_path / "blocks.json").write_text(json.dumps([(rel, line, src) for line, src in blocks(page, "python")]),
                                          encoding="utf-8")
    (tmp_path / "runner.py").write_text(RUNNER, encoding="utf-8")
    work = tmp_path / "work"
    work.mkdir()
    try:
        proc = subprocess.run([sys.executable, str(tmp_path / "runner.py"), str(tmp_path / "blocks.json")], cwd=work,
                              env=ENV, capture_output=True, text=True, timeout=PAGE_LIMIT_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{rel}: its code ran for more than {PAGE_LIMIT_S} s")
    assert proc.returncode == 0, f"{rel} failed:\n{proc.stderr[-4000:]}"


def test_site_builds_strict(tmp_path):
    site = tmp_path / "site"
    try:
        proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)], cwd=ROOT,
                              env=ENV, capture_output=True, text=True, timeout=BUILD_LIMIT_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f"mkdocs build took more than {BUILD_LIMIT_S} s")
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    assert "WARNING" not in out, out[-4000:]
    for name in ("fig1_setpoints", "fig2_block_diagram", "fig3_light_step", "fig4_light", "fig5_daylight"):
        assert (site / "figures" / f"{name}.png").stat().st_size > 10_000, name
    figures = (site / "figures" / "index.html").read_text(encoding="utf-8")
    assert "does not hold" in figures and "pbrlab:claims" not in figures  # the claims table, computed at build
    api = (site / "reference" / "control" / "index.html").read_text(encoding="utf-8")
    assert 'id="pbrlab.control.check.check_controller"' in api
