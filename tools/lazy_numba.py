"""Point every module of pbrlab at the lazy numba of :mod:`pbrlab.jit` (re-run it after a merge).

Each module-level ``import numba as nb`` (or ``import numba``) of ``pbrlab/`` becomes the relative
``from <dots> import jit as nb`` (``as numba``), so that the module's ``@nb.njit``, ``@nb.guvectorize``
and ``nb.prange`` stay as written and numba is loaded only when a compiled function is first needed.
The changed files' imports are then sorted again (``ruff check --select I --fix``). Imports of numba
inside a function (run after pbrlab needed numba anyway) and ``from numba import ...`` lines are left
as they are and listed, for a person to judge. Idempotent; ``--check`` only lists what it would change
(exit status 1 if anything).

Usage: ``python tools/lazy_numba.py [--check]`` from the repository root.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "pbrlab"
SKIP = {"jit.py", "numba_cache.py", "noise.py"}  # the lazy loader, the cache folder it sets first, and
# pbrlab.noise, which reads numba's ziggurat tables: imported only by loop.noise_draws, after jit.load()
LINE = re.compile(r"^import numba(?: as (?P<alias>\w+))?[ \t]*(?P<comment>#.*)?$", re.MULTILINE)
LEFT = re.compile(r"^(?P<indent>[ \t]*)(?:import numba\b|from numba\b).*$", re.MULTILINE)


def convert(text: str, depth: int) -> tuple[str, list[str]]:
    """``text``, a module ``depth`` packages below pbrlab (0: pbrlab/x.py), converted; the numba imports left in it."""
    dots = "." * (depth + 1)

    def repl(m: re.Match) -> str:
        comment = f"  {m['comment']}" if m["comment"] else ""
        return f"from {dots} import jit as {m['alias'] or 'numba'}{comment}"

    new = LINE.sub(repl, text)
    left = [f"{new[:m.start()].count(chr(10)) + 1}: {m.group(0).strip()}" for m in LEFT.finditer(new)]  # line: text
    return new, left


def main(argv: list[str]) -> int:
    """Convert (or, with ``--check``, list) the modules of pbrlab; the exit status."""
    check = "--check" in argv
    changed, notes = [], []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name in SKIP and path.parent == PACKAGE:
            continue
        new, left = convert(path.read_text(), len(path.relative_to(PACKAGE).parts) - 1)
        rel = path.relative_to(ROOT)
        notes += [f"{rel}:{line} (left as is)" for line in left]
        if new != path.read_text():
            changed.append(path)
            if not check:
                path.write_text(new)
    for path in changed:
        print(f"{'would convert' if check else 'converted'} {path.relative_to(ROOT)}")
    for note in notes:
        print(note)
    if changed and not check:
        subprocess.run([sys.executable, "-m", "ruff", "check", "--quiet", "--select", "I", "--fix",
                        *map(str, changed)], cwd=ROOT, check=False)
    return 1 if check and changed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
