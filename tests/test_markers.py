"""The markers of tests/conftest.py: what gets which, the slow list names real tests, and the default run leaves out
the slow, browser and interop tests while ``-m ""`` (the README's test command) keeps them."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import ONE_WORKER, SLOW, TESTS, markers_of

ROOT = TESTS.parent


def test_markers_by_path():
    assert markers_of("live/interop/test_opcua_interop.py", "test_x") == {"live", "interop"}
    assert markers_of("live/test_gate.py", "test_x") == {"live"}
    assert markers_of("dashboard/test_browser.py", "test_x") == {"browser"}
    assert markers_of("dashboard/test_http.py", "test_x") == set()
    assert markers_of("interop/test_gym.py", "test_x") == set()  # Python-only (Gymnasium), not node-opcua
    assert markers_of("models/test_takache.py", "test_x") == set()


def _defined(path: Path) -> set[str]:
    """``name`` and ``Class::name`` of every function and method defined in a test file."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = set()
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            out.add(node.name)
        elif isinstance(node, ast.ClassDef):
            out |= {f"{node.name}::{f.name}" for f in node.body
                    if isinstance(f, ast.FunctionDef | ast.AsyncFunctionDef)}
    return out


@pytest.mark.parametrize("entry", sorted(SLOW))
def test_every_slow_entry_names_a_test(entry):
    """A slow entry whose test was renamed or removed would silently put nothing in the slow set."""
    rel, _, name = entry.partition("::")
    path = TESTS / rel
    assert path.is_file(), f"{entry}: no file tests/{rel}"
    if name:
        assert name in _defined(path), f"{entry}: tests/{rel} defines no {name}"
        assert "slow" in markers_of(rel, name)


@pytest.mark.parametrize("rel", sorted(ONE_WORKER))
def test_every_one_worker_file_exists_and_has_a_module_fixture(rel):
    """An entry of ONE_WORKER is there for its module-scoped fixture: a renamed file or a dropped fixture shows."""
    path = TESTS / rel
    assert path.is_file(), f"ONE_WORKER: no file tests/{rel}"
    assert re.search(r"@pytest\.fixture\(scope=\"module\"", path.read_text(encoding="utf-8")), rel


def test_the_readme_command_spreads_the_tests_over_workers():
    text = (ROOT / "scripts" / "test").read_text(encoding="utf-8")
    assert '-n "${PBRLAB_TEST_WORKERS:-auto}" --dist loadgroup' in text  # loadgroup: ONE_WORKER's groups hold
    import xdist  # noqa: F401  (the test extra installs it)


def _collected(*args: str) -> tuple[int, int]:
    """(selected, deselected) counts of ``pytest --collect-only`` on ``args`` in the repository."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", *args],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    last = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else ""
    sel = re.search(r"(\d+)(?:/\d+)? tests? collected", last)
    des = re.search(r"(\d+) deselected", last)
    assert r.returncode in (0, 5) and (sel or des), r.stdout[-2000:] + r.stderr[-2000:]
    if sel and "/" in sel.group(0):  # "3/10 tests collected (7 deselected)"
        return int(sel.group(1)), int(des.group(1)) if des else 0
    return (int(sel.group(1)) if sel else 0), (int(des.group(1)) if des else 0)


def test_default_run_leaves_out_browser_and_interop_and_full_run_keeps_them():
    files = ("tests/dashboard/test_browser.py", "tests/live/interop/test_opcua_interop.py")
    selected, deselected = _collected(*files)
    assert selected == 0 and deselected > 0
    selected, deselected = _collected("-m", "", *files)
    assert selected > 0 and deselected == 0
