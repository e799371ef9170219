"""The markers of the test suite, given by path and name here rather than in each test file.

* ``live``: every test under tests/live/ (OPC UA over loopback, the live runtime, its historian).
* ``interop``: every test under tests/live/interop/ (they need node-opcua, installed by ``npm ci``).
* ``browser``: every test of tests/dashboard/test_browser.py (Debian's chromium and chromedriver).
* ``slow``: the tests listed in :data:`SLOW` (a test file, or a file and a test name without its
  parameters), each measured over about 5 s alone on an idle 2-core machine with
  ``pytest -m "" --durations=0``; and every test of a file listed there.

A bare ``pytest -q`` runs every test but the slow, browser and interop ones (``addopts`` in
pyproject.toml); ``bash scripts/test`` (the README's test command, run by .ci/run) and
``pytest -m ""`` run them all.
"""

from __future__ import annotations

from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent

SLOW: frozenset[str] = frozenset()
"""Slow tests: ``"path/of/file.py"`` (every test of that file, relative to tests/) or ``"path/of/file.py::name"``."""

BY_FOLDER = {"live": "live", "live/interop": "interop"}
"""Folder (relative to tests/) -> the marker every test under it gets."""
BY_FILE = {"dashboard/test_browser.py": "browser"}
"""File (relative to tests/) -> the marker every test of it gets."""


def _where(item: pytest.Item) -> tuple[str, str] | None:
    """(file relative to tests/ in POSIX form, ``Class::test`` or ``test`` without parameters) of a test, else None."""
    try:
        rel = Path(str(item.path)).resolve().relative_to(TESTS).as_posix()
    except ValueError:
        return None
    name = item.nodeid.split("::", 1)[1].split("[", 1)[0] if "::" in item.nodeid else ""
    return rel, name


def markers_of(rel: str, name: str) -> set[str]:
    """The markers this file gives the test ``name`` of the file ``rel`` (relative to tests/)."""
    out = {marker for folder, marker in BY_FOLDER.items() if rel.startswith(folder + "/")}
    if rel in BY_FILE:
        out.add(BY_FILE[rel])
    if rel in SLOW or f"{rel}::{name}" in SLOW:
        out.add("slow")
    return out


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Add the markers of :func:`markers_of` to each collected test under tests/."""
    for item in items:
        where = _where(item)
        if where is None:
            continue
        for marker in sorted(markers_of(*where)):
            item.add_marker(marker)


def pytest_report_header(config: pytest.Config) -> str | None:
    """Say, when the default selection is in force, how to run every test."""
    if config.getoption("markexpr", ""):
        return f"markers: -m {config.getoption('markexpr')!r}; bash scripts/test or pytest -m \"\" runs every test"
    return None
