"""Fill the package's numba cache once, before a full run's tests start, without compiling anything twice.

On a cold cache (a fresh clone: CI) every process that meets a compiled function first compiles it: the
closed loop of the built-in laws is one function of about 1.7 MB of machine code per signature (with or
without an LED, with or without the sensors' draws), a minute or more of one core each. Measured in a
full run (``pytest -m "" -n 2``) on a cold cache, the two xdist workers and the child processes that
tests spawn (``pbrlab simulate``, ``serve-plant``, sweep workers) compiled the same signatures side by
side in the first minutes, each for itself.

:func:`warm` runs :data:`TARGETS` (public calls that compile the common signatures), each under a lock
of its own in a folder every worker of the run shares: a worker takes the targets whose lock is free, so
that two workers compile different ones at once, then waits for those another worker holds (then loaded
from the cache it saved, in a second). On a warm cache the whole costs a few seconds. A target that fails
only warns: the tests that meet the same call fail on their own, with their own message.

Nothing is asserted here and no test depends on it: it only moves compilations that the tests would make
anyway to the start, one process each.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np


def _loop() -> None:
    """The closed loop of the built-in laws, one run (``simulate``: one group, no LED, no sensor)."""
    from pbrlab import get_scenario, simulate
    from pbrlab.control import PIController

    simulate(get_scenario("light-step"), PIController(Ts=0.1), seed=1)


def _loop_batch() -> None:
    """More runs than a group (the parallel ``run``), recorded and not, without and with a sensor law."""
    from pbrlab.batch import simulate_batch
    from pbrlab.loop import GROUP

    n = GROUP + 1
    simulate_batch({"controller": ["pi"] * n, "seed": list(range(n))}, "light-step")
    simulate_batch({"controller": ["pi"] * n, "seed": list(range(n))}, "light-step", record=True)
    simulate_batch({"controller": ["backlight"] * n, "seed": list(range(n))}, "light-step")


def _loop_sensors() -> None:
    """One run of a law that reads a sensor (the loop with the sensors' draws)."""
    from pbrlab import get_scenario, registry, simulate

    simulate(get_scenario("light-step"), registry.get_kind("backlight").make(), seed=1, sensors=("light_back",))


def _loop_led() -> None:
    """One run with an LED, with and without a sensor law (the loop with the LED)."""
    from pbrlab import get_scenario, registry, simulate
    from pbrlab.control import LightBounds

    sc = get_scenario("led")
    simulate(sc, registry.get_kind("pi").make(), led=LightBounds(q_init=300.0, rate=200.0), seed=1)
    simulate(sc, registry.get_kind("backlight-led").make(), led=LightBounds(q_init=300.0, rate=200.0), seed=1,
             sensors=("light_back",))


def _python_loop() -> None:
    """The plant step a user's controller meets (the Python loop over the compiled core)."""
    from pbrlab import get_scenario, simulate

    class Half:
        def reset(self) -> None:
            pass

        def step(self, sample):  # noqa: ANN001, ANN202 (a user's controller)
            return 0.5 * sample.y_ref

    simulate(get_scenario("light-step"), Half(), seed=1)


def _gym() -> None:
    """The Gymnasium envs' kernels (one reactor, then two, in parallel and serial), where gymnasium is installed."""
    try:
        from pbrlab.interop.gym import EnvRanges, PBREnv
    except ImportError:  # the interop extra is missing: the env's tests say so
        return
    env = PBREnv(ranges=EnvRanges.fixed("light-step", noise=0.01))
    env.reset(seed=0)
    for _ in range(3):
        env.step(0.1)
    from pbrlab.interop.gym_vector import PBRVectorEnv

    for parallel in (True, False):
        venv = PBRVectorEnv(2, parallel=parallel)
        venv.reset(seed=0)
        for _ in range(3):
            venv.step(np.full((2, 1), 0.1))


TARGETS: dict[str, Callable[[], None]] = {
    "loop-led": _loop_led, "loop": _loop, "loop-sensors": _loop_sensors, "gym": _gym, "python-loop": _python_loop,
    "loop-batch": _loop_batch,
}
"""Name -> a call that compiles (or loads) one part of the package; the slowest first (measured alone on a cold
cache: 83, 46, 44, 20, 5 and 24 s)."""

AFTER: dict[str, tuple[str, ...]] = {"loop-batch": ("loop", "loop-sensors")}
"""Name -> the targets it is to wait for: the parallel ``run`` calls the one-group function of the same signature,
which it would otherwise compile again while another process compiles it."""


def _run(name: str, fn: Callable[[], None], done: Path) -> None:
    if done.exists():
        return
    try:
        fn()
    except Exception as exc:  # noqa: BLE001 (a warm-up only: the tests that make this call report it)
        warnings.warn(f"warming the numba cache: {name} failed: {exc!r}", RuntimeWarning, stacklevel=2)
    done.touch()


def warm(folder: Path, timeout: float = 1800.0) -> dict[str, float]:
    """Run every target of :data:`TARGETS` once among the processes that share ``folder``; seconds per target run here.

    A target whose lock another process holds, or one whose :data:`AFTER` targets are not done yet, is left for
    later, then waited for (at most ``timeout`` s, a hang guard: past it the target runs here as well).
    """
    from filelock import FileLock, Timeout

    folder.mkdir(parents=True, exist_ok=True)
    spent: dict[str, float] = {}
    later = []
    for name, fn in TARGETS.items():
        lock = FileLock(str(folder / f"{name}.lock"))
        if not all((folder / f"{first}.done").exists() for first in AFTER.get(name, ())):
            later.append((name, fn, lock))
            continue
        try:
            lock.acquire(timeout=0)
        except Timeout:
            later.append((name, fn, lock))
            continue
        try:
            _timed(name, fn, folder, spent)
        finally:
            lock.release()
    for name, fn, lock in later:  # in the order of TARGETS: a target after the ones it waits for
        try:
            lock.acquire(timeout=timeout)
        except Timeout:
            pass
        try:
            _timed(name, fn, folder, spent)
        finally:
            if lock.is_locked:
                lock.release()
    return spent


def _timed(name: str, fn: Callable[[], None], folder: Path, spent: dict[str, float]) -> None:
    """:func:`_run` of one target, its seconds put in ``spent``."""
    t0 = time.monotonic()
    _run(name, fn, folder / f"{name}.done")
    spent[name] = time.monotonic() - t0
