"""The compiled sampled-data closed loop: the laws between two steps of the core, many runs at once.

One engine serves :func:`pbrlab.simulate.simulate` (a single run of a built-in controller is a batch of one)
and :func:`pbrlab.batch.simulate_batch`. :func:`run_loops` takes runs GROUP at a time per thread
(``prange``, one group a work item, so that a loaded machine's threads share the groups), their time loops
in lockstep so that the independent exp/log/sqrt chains of the group overlap. At each sample the laws step
law by law (each law's lanes in a loop of their own: one loop holds one law's step, so the CPU overlaps the
lanes' chains), then one loop over the lanes feeds the figures (the interval that ends there, then the
sample, what the plan says of both read once for all lanes) and applies the pump. What happens between two
decisions (the pump's clip, the plant step in SIMD lanes, the measurement noise, the figures of
:mod:`pbrlab.metrics`) is the core, :func:`pbrlab.core.actuate` and :func:`pbrlab.core.interval`, the very
step a user's Python controller (:class:`pbrlab.core.Core`) and the Gymnasium envs drive; the controllers
are the compiled steps of the registered laws (:mod:`pbrlab.control.law`, :data:`pbrlab.registry.LAWS`).

Static dispatch
---------------
numba inlines a law's step only if it knows the function when it compiles the loop. The loop's source is
therefore generated from the registered laws (:func:`dispatch_source`: one branch per law, on its code),
written once to a file named by the digest of that source and imported (:func:`engine`), so numba compiles
it once and caches it on disk; registering a law changes the source, hence the file. Every law's state is
flat: a float and an int row per run in two arrays of the group. Per sample the loop touches only the
group's own arrays (what is per run is copied into them once); the core's steps, the accumulators and the
laws' steps are inlined (numba's IR inliner): a call or a view of a shared table costs atomic increfs and
decrefs at every sample (issue 15). No law computes with ``fastmath``, so an inlined step has the bits of
the step a Python loop calls (tests hold it).

At sample k run i measures y = X (1 + noise_i eps_ik), its controller returns u, the loop applies D = u
clipped to the loop's bounds (the controller's own bounds act first) and holds it over [t_k, t_k+1); the
iP is told the D applied.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import sys
import tempfile
import threading
import types
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import jit
from .loop_source import TEMPLATE, law_step
from .metrics import NFIG, NRUN, Plan
from .models.kernels import NPACK
from .registry import LAWS, version

GROUP = 64
"""Runs a thread advances side by side."""
# the controller's own bounds and start: columns of Runs.lim
L_DMIN, L_DMAX, L_DINIT = range(3)


@dataclass
class Runs:
    """N runs packed for the compiled loop (one row each).

    Attributes
    ----------
    kind : ndarray of int, shape (N,)
        Controller code (the index of its law in :data:`pbrlab.registry.LAWS`).
    plant : ndarray, shape (N, NPACK)
        Packed plant (:func:`pbrlab.models.kernels.pack`).
    fp, ip : ndarray, shape (N, W) and (N, V)
        The law's float and int parameters (its own layout, :mod:`pbrlab.control.law`), zero-padded.
    n_fs, n_is : ndarray of int, shape (N,)
        Sizes of the law's float and int state.
    lim : ndarray, shape (N, 3)
        The controller's D_min, D_max and D_init [h^-1].
    diag : ndarray of int, shape (N,)
        Index in the float state of the diagnostic recorded with the trajectory (-1: none).
    X0, noise, seed : ndarray, shape (N,)
        Initial biomass [kg m^-3]; noise standard deviation (fraction of X); noise seed (int).
    led : ndarray, shape (N, 4)
        The run's LED, columns :data:`LED_COLUMNS`: q_init, q_min, q_max [µmol m^-2 s^-1] and rate
        [µmol m^-2 s^-1 h^-1]; a row of nan: no LED.
    sensor_noise : ndarray, shape (N, 2)
        Noise level of the sensors a run's law reads (light_back, oxygen_rate; fractions of the value).
    """

    kind: NDArray[np.int64]
    plant: NDArray[np.float64]
    fp: NDArray[np.float64]
    ip: NDArray[np.int64]
    n_fs: NDArray[np.int64]
    n_is: NDArray[np.int64]
    lim: NDArray[np.float64]
    diag: NDArray[np.int64]
    X0: NDArray[np.float64]
    noise: NDArray[np.float64]
    seed: NDArray[np.int64]
    led: NDArray[np.float64]
    sensor_noise: NDArray[np.float64]

    @property
    def N(self) -> int:
        """Number of runs."""
        return int(self.kind.size)

    def rows(self, a: int, b: int) -> Runs:
        """Runs a..b-1 (a, b: counts)."""
        return Runs(*(getattr(self, f)[a:b] for f in _FIELDS))

    def put(self, i: int | slice | NDArray[np.int64], code: int, packed) -> None:
        """Write the rows ``i`` (int, slice or int array) of the law of code ``code`` from its
        :class:`~pbrlab.control.law.Packed` ``packed`` (its parameters and state sizes)."""
        law = LAWS[code]
        self.kind[i] = code
        self.fp[i, :law.n_fp] = packed.fp
        self.ip[i, :law.n_ip] = packed.ip
        self.n_fs[i], self.n_is[i] = packed.n_fs, packed.n_is
        self.lim[i, L_DINIT] = packed.D_init
        self.diag[i] = law.diagnostic[1] if law.diagnostic is not None else -1


    @property
    def lit(self) -> bool:
        """True when a run has an LED."""
        return bool(np.isfinite(self.led[:, 0]).any())


_FIELDS = ("kind", "plant", "fp", "ip", "n_fs", "n_is", "lim", "diag", "X0", "noise", "seed", "led", "sensor_noise")
LED_COLUMNS = ("q_led_init", "q_led_min", "q_led_max", "q_led_rate")
"""The LED's columns of a run (:attr:`Runs.led`; the run-table columns of :func:`pbrlab.batch.simulate_batch`)."""


def put_led(runs: Runs, i: int | slice | NDArray[np.int64], led) -> None:
    """Give runs ``i`` the LED ``led`` (a :class:`~pbrlab.control.LightBounds`; None: no LED)."""
    runs.led[i] = np.nan if led is None else (led.q_init, led.q_min, led.q_max, led.rate)


def empty_runs(N: int) -> Runs:
    """N runs (N: a count) with every column zero (to be filled), sized for every registered law."""
    W = max([law.n_fp for law in LAWS] + [1])
    V = max([law.n_ip for law in LAWS] + [1])
    return Runs(np.zeros(N, np.int64), np.zeros((N, NPACK)), np.zeros((N, W)), np.zeros((N, V), np.int64),
                np.ones(N, np.int64), np.ones(N, np.int64), np.zeros((N, 3)), np.full(N, -1, np.int64), np.zeros(N),
                np.zeros(N), np.zeros(N, np.int64), np.full((N, 4), np.nan), np.zeros((N, 2)))


def noise_stream(seed: int, noise: float, n: int) -> NDArray[np.float64]:
    """eps (n+1,) of one run: ``numpy.random.default_rng(seed).standard_normal(n + 1)``, zeros when its relative
    noise [-] is 0 (only whether it is > 0 matters); n: samples of the run [count]."""
    return np.random.default_rng(int(seed)).standard_normal(n + 1) if noise > 0 else np.zeros(n + 1)


def noise_draws(runs: Runs, n: int) -> NDArray[np.float64]:
    """eps (N, n+1): :func:`noise_stream` of each of ``runs`` (their seeds and noise levels), n intervals a run
    [count], bit for bit, drawn in compiled code (:mod:`pbrlab.noise`)."""
    jit.load()  # numba, with its compile cache's folder set, before pbrlab.noise (compiled code) is imported
    from .noise import noise_draws as draws

    return draws(runs.seed, runs.noise, n)


# -- the compiled loop, its dispatch generated from the registered laws (the template: pbrlab.loop_source) --


def _where(fn) -> tuple[str, str] | None:
    """(module, name) by which ``fn`` (a numba function) can be imported, or None."""
    py = getattr(fn, "py_func", fn)
    mod, name = getattr(py, "__module__", None), getattr(py, "__qualname__", "")
    if not mod or mod == "__main__" or "." in name or "<" in name:
        return None
    try:
        found = getattr(importlib.import_module(mod), name, None)
    except ImportError:
        return None
    # the same function, whether ``fn`` or the module holds numba's dispatcher or pbrlab.jit's stand-in for it
    return (mod, name) if found is fn or getattr(found, "py_func", None) is py else None


def dispatch_source(laws=None) -> tuple[str, dict[str, object]]:
    """The source of the compiled loop for ``laws`` (default the registered ones) and the globals it needs
    besides its imports (the law functions that cannot be imported by name; empty in the usual case).

    Parameters
    ----------
    laws : sequence of Law, optional
        The laws, in code order.
    """
    laws = list(LAWS if laws is None else laws)
    imports, extra, reset, step, inline = [], {}, [], [], []
    for c, law in enumerate(laws):
        for fn, alias in ((law.step, f"_step{c}"), (law.reset, f"_reset{c}")):
            w = _where(fn)
            if w is None:
                extra[f"{alias}_law"] = fn
            else:
                imports.append(f"from {w[0]} import {w[1]} as {alias}_law")
        # the step inlined (no call, no reference counts per sample) under JIT; registry.register refuses a step of
        # other fastmath/error_model, so the copy has the bits of the step a Python loop or the gym env calls
        inline.append(f"_step{c} = nb.njit(inline='always', **JIT)(_step{c}_law.py_func)\n_reset{c} = _reset{c}_law")
        kw = "if" if c == 0 else "elif"
        reset.append(f"        {kw} kd == {c}:\n            _reset{c}(FS[g], IS[g], FPg[g], IPg[g], init)")
        step.append(law_step(c, law.extended, law.sensors))
    if not laws:
        reset, step = ["        pass"], ["        pass"]
    modules = ["pbrlab.loop", "pbrlab.loop_source", "pbrlab.core", "pbrlab.models.backlight", "pbrlab.control.law",
               "pbrlab.control.base", "pbrlab.metrics", "pbrlab.models.flow",
               "pbrlab.models.kernels", "pbrlab.models.vmath", "pbrlab.models.domain",
               "pbrlab.models.params",  # inlined or baked in
               *sorted({getattr(f, "py_func", f).__module__ for law in laws for f in (law.step, law.reset)})]
    src = TEMPLATE.format(names=", ".join(law.name for law in laws), imports="\n".join(imports + inline),
                           group=GROUP, nlaw=len(laws),
                           reset="\n".join(reset), step="\n".join(step), sources=_fingerprint(modules))
    return src, extra


def _fingerprint(modules: list[str]) -> str:
    """A digest of the source files of ``modules``: numba's cache of the generated loop knows only that file's
    time, so a change of a law's (or the plant's) source must give another file, hence a fresh compile."""
    h = hashlib.sha256()
    for name in modules:
        mod = importlib.import_module(name)
        path = getattr(mod, "__file__", None)
        try:
            with open(path, "rb") as fh:  # type: ignore[arg-type]
                h.update(fh.read())
        except (OSError, TypeError):  # no source file (a frozen or built-in module): its name stands for it
            h.update(name.encode())
    return h.hexdigest()[:16]


def _cache_folder() -> str:
    """Where the generated loop is written (and numba caches it): next to the package, else the user's cache."""
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "__pycache__", "laws")
    for folder in (os.environ.get("PBRLAB_LOOP_DIR"), here,
                   os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "pbrlab", "laws"),
                   os.path.join(tempfile.gettempdir(), f"pbrlab-laws-{os.getuid() if hasattr(os, 'getuid') else 0}")):
        if not folder:
            continue
        try:
            os.makedirs(folder, exist_ok=True)
            tempfile.TemporaryFile(dir=folder).close()
            return folder
        except OSError:
            continue
    raise OSError("no writable folder for pbrlab's generated loop; set PBRLAB_LOOP_DIR")


def _build(laws) -> types.ModuleType:
    """The module of the compiled loop for ``laws``: written to a file and imported (numba caches it on disk),
    or, when a law function cannot be imported by name, compiled from the source in memory (not cached)."""
    src, extra = dispatch_source(laws)
    digest = hashlib.sha256(src.encode()).hexdigest()[:16]
    name = f"pbrlab_loop_{digest}"
    if name in sys.modules:
        return sys.modules[name]
    if extra:  # a law defined where it cannot be imported from (a script, a closure): compiled, not cached
        mod = types.ModuleType(name)
        mod.__dict__.update(extra)
        exec(compile(src.replace("cache=True", "cache=False").replace("**JIT)", "**{**JIT, 'cache': False})"),
                     f"<{name}>", "exec"), mod.__dict__)
        sys.modules[name] = mod
        return mod
    path = os.path.join(_cache_folder(), f"{name}.py")
    try:
        with open(path, encoding="utf-8") as fh:
            same = fh.read() == src
    except OSError:
        same = False
    if not same:  # written once (a rewrite would change the file's time and void numba's cache)
        tmp = f"{path}.{os.getpid()}.tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(src)
        os.replace(tmp, path)
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
    except BaseException:
        del sys.modules[name]  # never leave a half-run module for the next look-up
        raise
    return mod


_engine: dict[int, types.ModuleType] = {}
_ENGINE_LOCK = threading.RLock()


def engine() -> types.ModuleType:
    """The compiled loop of the registered laws (built when the law set changes; thread-safe)."""
    v = version()
    mod = _engine.get(v)
    if mod is not None:
        return mod
    with _ENGINE_LOCK:  # a Dask worker's threads: one builds, the others wait (a half-run module has no ``run``)
        return _engine_locked(v)


def _engine_locked(v: int) -> types.ModuleType:
    if v not in _engine:
        jit.load()  # numba itself in the generated module, as eager numba would give it (one cache entry)
        _engine.clear()
        _engine[v] = _build(LAWS)
    return _engine[v]


@dataclass(frozen=True)
class Case:
    """What every run of one call shares: the sampling grid, the light, the reference and the figures' plan.

    Attributes
    ----------
    t, q0, y_ref, y_ref_dot : ndarray, shape (n+1,)
        Samples [h], light [µmol m^-2 s^-1], reference [kg m^-3] and its slope [kg m^-3 h^-1].
    q_stage : ndarray, shape (n, 2 n_sub + 1)
        Light at the RK4 half-substeps of each interval.
    h, D_min, D_max, washout_x : float
        RK4 substep [h]; the loop's bounds on D [h^-1]; washout level [kg m^-3].
    plan : Plan
        Phases of the figures.
    """

    t: NDArray[np.float64]
    q0: NDArray[np.float64]
    y_ref: NDArray[np.float64]
    y_ref_dot: NDArray[np.float64]
    q_stage: NDArray[np.float64]
    h: float
    D_min: float
    D_max: float
    plan: Plan
    washout_x: float


def run_loops(runs: Runs, case: Case, eps: NDArray, record: bool, out: NDArray, run_out: NDArray,
              traj: tuple[NDArray, NDArray, NDArray, NDArray] | None = None, *,
              draws: tuple[NDArray, NDArray] | None = None, led_traj: NDArray | None = None,
              sensor_traj: tuple[NDArray, NDArray] | None = None, led_out: NDArray | None = None) -> None:
    """Simulate ``runs`` on ``case``; fills ``out`` (N, P, NFIG), ``run_out`` (N, NRUN) and, if ``record``, ``traj``.

    ``traj`` is (X, y, D, F_est), each (N, n+1), written in place. With an LED in a run (:attr:`Runs.led`),
    ``led_traj`` (N, n+1) gets, if ``record``, the LED light applied over each interval [µmol m^-2 s^-1], and
    ``led_out`` (N,) its integral over the run [µmol m^-2 s^-1 h] (nan for a run without an LED). ``draws``
    (light_back, oxygen_rate), each (N, n+1), are the draws of the sensors the runs' laws read
    (:func:`pbrlab.sensors.loop_draws`), and ``sensor_traj`` (N, n+1) each gets, if ``record``, those readings.
    """
    one = np.empty((1, 1))
    if traj is None:
        traj = tuple(np.empty((1, 1)) for _ in range(4))
    pl = case.plan
    mod = engine()
    if draws is None:
        if any(LAWS[c].sensors for c in np.unique(runs.kind)):
            raise ValueError("a run's law reads sensors: pass their draws (pbrlab.sensors.loop_draws)")
        draws = (None, None)  # the loop compiled without the sensors (numba prunes their branches)
    if sensor_traj is None and record and draws[0] is not None:
        sensor_traj = (np.empty(draws[0].shape), np.empty(draws[1].shape))  # the law's readings, not kept
    sb, so = sensor_traj if sensor_traj is not None else (one, one)
    lit = runs.lit
    if led_traj is None:
        if record and lit:
            raise ValueError("a run has an LED: pass led_traj (N, n+1) to record its light")
        led_traj = one
    led_out = np.full(runs.N, np.nan) if led_out is None else led_out
    led = runs.led if lit else None  # None: the loop compiled without the LED (numba prunes its branches)
    args = (runs.kind, runs.plant, runs.fp, runs.ip, runs.n_fs, runs.n_is, runs.lim, runs.diag, runs.X0, runs.noise,
            eps, led, runs.sensor_noise, *draws, case.t, case.q0, case.q_stage, case.y_ref, case.y_ref_dot,
            case.h, case.D_min, case.D_max, pl.r, pl.r_next, pl.phase, pl.first, pl.closes, pl.jump, pl.tail,
            pl.bounds, case.washout_x, bool(record), *traj, led_traj, sb, so, out, run_out, led_out)
    if runs.N <= GROUP:  # one group (a simulate): no thread pool to wake, which a loaded machine makes slow
        mod.group(0, *args)
        return
    import numba  # loaded by engine()

    old = numba.set_parallel_chunksize(1)  # one group a work item: no thread waits on a descheduled one's share
    try:
        mod.run(*args)
    finally:
        numba.set_parallel_chunksize(old)

__all__ = ["GROUP", "LED_COLUMNS", "NFIG", "NRUN", "Case", "Runs", "dispatch_source", "empty_runs", "engine",
           "noise_draws", "noise_stream", "put_led", "run_loops"]
