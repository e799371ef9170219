"""Process measurements shared by the benchmark scripts: best-of timing and peak resident memory.

No pbrlab import here: :mod:`bench_versions` runs it under any source tree.
"""

from __future__ import annotations

import resource
import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def best_of(fn: Callable[[], T], repeat: int) -> tuple[float, T]:
    """Best wall time [s] of ``repeat`` >= 1 calls of ``fn`` and the last result."""
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def peak_rss_mib() -> float:
    """Peak resident set size of this process [MiB].

    Linux keeps ``ru_maxrss`` across ``exec``: a child started by a process that already
    held 500 MiB reports at least that. The high-water mark of the process's own address
    space, ``VmHWM`` in /proc/self/status, starts afresh at exec; it is used where it
    exists, ``getrusage(RUSAGE_SELF).ru_maxrss`` (KiB on Linux) elsewhere.
    """
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
