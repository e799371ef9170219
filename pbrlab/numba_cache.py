"""Where numba keeps pbrlab's compiled functions; :func:`numba_cache_dir` runs before pbrlab imports numba.

numba's ``cache=True`` writes next to the package (``__pycache__``), else to the user-wide
cache (``$XDG_CACHE_HOME/numba``, by default ``~/.cache/numba``): a read-only install works
through the second. Where neither can be written (a read-only install run without a writable
home) numba refuses to decorate, and pbrlab's first compiled function would fail; then, and only if
``NUMBA_CACHE_DIR`` is unset, the cache goes to ``<tempdir>/pbrlab-numba-cache-<uid>``
(:data:`FALLBACK`). :func:`pbrlab.jit.load` calls it before it imports numba and builds pbrlab's
compiled functions (``import pbrlab`` itself loads neither numba nor this check).
"""

from __future__ import annotations

import os
import sys
import tempfile

FALLBACK = os.path.join(tempfile.gettempdir(), f"pbrlab-numba-cache-{os.getuid() if hasattr(os, 'getuid') else 0}")
"""The compile cache used when neither numba's in-tree nor its user-wide cache is writable."""


def _writable(folder: str) -> bool:
    """Whether a file can be made in ``folder`` (created if missing), as numba checks it."""
    try:
        os.makedirs(folder, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
        return True
    except OSError:
        return False


def numba_cache_dir() -> str | None:
    """Set and return :data:`FALLBACK` as numba's cache folder where it needs one, else None (nothing set)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    tree = os.path.join(os.path.dirname(os.path.abspath(__file__)), "__pycache__")
    user = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "numba")
    if _writable(tree) or _writable(user):
        return None
    os.environ["NUMBA_CACHE_DIR"] = FALLBACK
    if "numba" in sys.modules:  # numba read the variable when it was imported (by the user, before pbrlab)
        from numba.core import config

        config.CACHE_DIR = FALLBACK
    return FALLBACK
