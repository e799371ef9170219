"""The README's Python snippets: each ```python block runs on its own (issue 16, item 10).

A reader copies one block, not the page: each block runs alone, in a fresh Python process (nothing
imported or defined by another block), in a temporary working folder. A block that needs an optional
stack (Gymnasium, python-control) is skipped only when that stack is not installed. The wall-clock
limit is a hang guard, never the measurement.
"""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.test_docs import blocks

ROOT = Path(__file__).resolve().parents[1]
BLOCKS = blocks(ROOT / "README.md", "python")
BLOCK_LIMIT_S = 300
"""Wall-clock bound of one block [s] (a hang guard: a block takes seconds, more on a loaded machine)."""
ENV = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
OPTIONAL = {r"\bgymnasium\b": "gymnasium", r"\blti\b": "control"}
"""A word of a block, and the optional module (an extra of pyproject.toml) a block that holds it needs."""

RUNNER = """
import sys
path, line, src = sys.argv[1], int(sys.argv[2]), sys.stdin.read()
exec(compile("\\n" * line + src, path, "exec"), {"__name__": "__main__"})   # padded: tracebacks give README's line
"""


def test_the_readme_has_its_python_blocks():
    assert len(BLOCKS) >= 4  # In Python, the batch engine, check_controller, Neighbouring ecosystems


@pytest.mark.parametrize("line, src", BLOCKS, ids=[f"README.md:{line + 1}" for line, _ in BLOCKS])
def test_each_python_block_runs_on_its_own(line, src, tmp_path):
    for word, module in OPTIONAL.items():
        if re.search(word, src) and importlib.util.find_spec(module) is None:
            pytest.skip(f"needs {module}, not installed (pip install -e '.[all]')")
    try:
        proc = subprocess.run([sys.executable, "-c", RUNNER, "README.md", str(line)], input=src, cwd=tmp_path,
                              env=ENV, capture_output=True, text=True, timeout=BLOCK_LIMIT_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f"the README's block at line {line + 1} ran for more than {BLOCK_LIMIT_S} s")
    assert proc.returncode == 0, f"the README's block at line {line + 1} failed on its own:\n{proc.stderr[-4000:]}"
