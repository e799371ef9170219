"""Start-up (issue 15, item 5): what ``import pbrlab`` and the command's help load, and the lazy numba of pbrlab.jit.

Each check runs in a fresh interpreter (what is loaded is a property of a process). The loads are
read from ``sys.modules``, never timed (the timings are ``benchmarks/bench_startup.py``'s). The lazy
loader is compared with eager numba: the same runs in a process where numba was loaded before any
module of pbrlab (so every decorator of :mod:`pbrlab.jit` is numba's own) give the same bits, and
the lazy process loads every compiled function from the cache the eager one left (no compilation).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHILD_TIMEOUT = 600  # s: a hang guard only (a cold compile cache costs a minute or two here)
OPTIONAL = ("gymnasium", "asyncua", "casadi", "control", "starlette", "uvicorn", "dask", "distributed",
            "cryptography", "mkdocs", "cma")
"""Top-level modules of the optional stacks (the extras of pyproject.toml; ``control`` is python-control)."""
HEAVY = ("numba", "llvmlite", "scipy", "matplotlib", "pyarrow")
"""Core dependencies that the help of the command never needs (each costs 0.1-0.5 s to import)."""
NAMES = HEAVY + OPTIONAL
SIMULATE_NEVER = ("scipy.optimize", "scipy.integrate", "matplotlib", "pyarrow", "asyncio", *OPTIONAL)
"""What the first ``pbrlab simulate`` never needs: numba and scipy.linalg (which numba imports for its BLAS) it
does; scipy.optimize (0.5-1 s) only the setpoint map and the attainable reference use."""


def child(code: str, *args: str, env: dict | None = None) -> dict:
    """Run ``code`` in a fresh interpreter; the JSON object it prints last."""
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(code), *args], capture_output=True, text=True,
                       timeout=CHILD_TIMEOUT, cwd=ROOT, env={**os.environ, **(env or {})})
    assert r.returncode == 0, r.stderr[-4000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


LOADED = """
    import json, sys
    NAMES = sys.argv[1:]
    def loaded(names):
        return sorted(n for n in names if n in sys.modules)
"""


def test_import_pbrlab_loads_nothing_heavy():
    out = child(LOADED + """
    import pbrlab
    mods = sorted(m for m in sys.modules if m == "pbrlab" or m.startswith("pbrlab."))
    print(json.dumps({"heavy": loaded(NAMES), "numpy": "numpy" in sys.modules, "pbrlab": mods,
                      "hooked": any(type(f).__module__ == "pbrlab.registration" for f in sys.meta_path)}))
    """, *NAMES)
    assert out["heavy"] == [] and not out["numpy"], out
    assert out["pbrlab"] == ["pbrlab", "pbrlab.registration"], out
    assert out["hooked"], "no import hook waits for gymnasium"


def test_help_of_every_command_loads_no_compiled_code_nor_optional_stack():
    """``pbrlab --help`` and then every ``pbrlab CMD --help`` in one process: nothing heavy loaded at the end."""
    out = child(LOADED + """
    import argparse, contextlib, io
    from pbrlab.cli import build_parser, main

    def paths(parser, path):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    yield [*path, name]
                    yield from paths(sub, [*path, name])

    def help_of(path):
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            try:
                main([*path, "--help"])
            except SystemExit as exc:
                assert exc.code == 0, (path, exc.code)
        return buf.getvalue()

    top = help_of([])
    after_top = loaded(NAMES)
    cmds = list(paths(build_parser(), []))
    texts = {" ".join(p): help_of(p) for p in cmds}
    print(json.dumps({"top": top, "after_top": after_top, "after_all": loaded(NAMES), "cmds": sorted(texts),
                      "asyncio": "asyncio" in sys.modules,
                      "empty": [c for c, t in texts.items() if "usage: pbrlab" not in t]}))
    """, *NAMES)
    assert "usage: pbrlab" in out["top"] and "simulate" in out["top"]
    assert out["after_top"] == [], f"`pbrlab --help` loaded {out['after_top']}"
    assert not out["asyncio"], "the help loaded asyncio (only the live commands need it, when they run)"
    assert {"simulate", "reproduce", "serve-plant", "live certs", "log export"} <= set(out["cmds"]), out["cmds"]
    assert out["empty"] == []
    assert out["after_all"] == [], f"the help of the commands loaded {out['after_all']}"


def test_first_simulate_loads_only_what_it_uses(tmp_path):
    out = child(LOADED + """
    import contextlib, io
    from pbrlab.cli import main
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        status = main(["simulate", "light-step", "--out", sys.argv[-1]])
    print(json.dumps({"status": status, "loaded": loaded(NAMES[:-1])}))
    """, *SIMULATE_NEVER, str(tmp_path / "run"))
    assert out["status"] == 0 and (tmp_path / "run" / "metrics.json").is_file()
    assert out["loaded"] == [], f"`pbrlab simulate light-step` loaded {out['loaded']}"


RUNS = """
    import hashlib, json, sys
    if sys.argv[1] == "eager":
        import pbrlab.jit
        pbrlab.jit.load()  # numba first: every decorator of pbrlab.jit is then numba's own
    import numpy as np
    import pbrlab
    from pbrlab import (LinearizingController, ModelFreeController, PIController, SimplifiedModel, TakacheModel,
                        get_scenario, simulate, simulate_many)
    import pbrlab.simulate, pbrlab.metrics, pbrlab.models.kernels as kernels
    before = "numba" in sys.modules

    class Halving:  # a user's controller: the Python loop over the same compiled plant step
        def reset(self):
            pass
        def step(self, sample):
            return 0.5 * sample.y_ref

    digest = hashlib.sha256()
    def add(*arrays):
        for a in arrays:
            digest.update(np.ascontiguousarray(a, dtype=float).tobytes())

    sc = get_scenario("light-step")
    for c in (ModelFreeController(), LinearizingController(), PIController(), Halving()):
        tr = simulate(sc, c, noise=0.01, seed=3)
        add(tr.t, tr.X, tr.y, tr.D, *tr.extras.values())
    for tr in simulate_many(sc, [ModelFreeController(), PIController()], noise=0.02, seed=[1, 2]):
        add(tr.X, tr.D)
    rng = np.random.default_rng(0)
    X, q = rng.uniform(0.01, 5.0, 20000), rng.uniform(50.0, 1500.0, 20000)
    for m in (TakacheModel(), SimplifiedModel()):
        add(m.specific_growth_rate(X[:100], q[:100]), m.growth_rate(X, q))  # the ufuncs, the parallel chunks

    dispatchers, lazy_left, misses = [], [], 0
    for name, mod in list(sys.modules.items()):
        if not name.startswith("pbrlab") or mod is None:
            continue
        for key, value in vars(mod).items():
            kind = type(value).__name__
            if kind == "LazyDispatcher":
                lazy_left.append(f"{name}.{key}")
            elif kind == "CPUDispatcher" and value.signatures:
                dispatchers.append(f"{name}.{key}")
                misses += sum(value.stats.cache_misses.values())
    print(json.dumps({"digest": digest.hexdigest(), "numba_before_first_call": before, "dispatchers": dispatchers,
                      "misses": misses, "used_lazy_left": [n for n in lazy_left if n.endswith(("mu", "advance"))]}))
"""


def test_lazy_numba_gives_the_bits_of_eager_numba_and_hits_the_cache():
    eager = child(RUNS, "eager")
    lazy = child(RUNS, "lazy")
    assert eager["numba_before_first_call"] and not lazy["numba_before_first_call"]
    assert lazy["digest"] == eager["digest"]
    # the compiled functions used are eager numba's (eager builds the ufuncs at import, and so compiles their callees)
    assert len(lazy["dispatchers"]) > 10 and set(lazy["dispatchers"]) <= set(eager["dispatchers"])
    assert lazy["used_lazy_left"] == []  # every used stand-in was swapped for its dispatcher
    assert lazy["misses"] == 0, "the lazy process compiled what the eager one had stored in the cache"


def test_stand_ins_forward_everything_and_probes_load_nothing():
    out = child("""
    import inspect, json, pickle, sys
    from pbrlab import jit as nb

    @nb.njit
    def inc(x):
        \"\"\"x + 1.\"\"\"
        return x + 1.0

    @nb.njit(cache=False, parallel=True)
    def twice_sum(n):
        s = 0.0
        for i in nb.prange(n):
            s += 2.0 * inc(float(i))  # a stand-in no module of pbrlab holds: numba types it as its dispatcher
        return s

    @nb.guvectorize(["void(float64, float64[:])"], "()->()")
    def inc_u(x, out):
        out[0] = inc(x)

    probes = [inspect.signature(inc) is not None, inc.__doc__, inc.__name__, callable(inc),
              hasattr(inc, "__array_function__"), repr(inc_u)]
    loaded_by_probes = "numba" in sys.modules
    values = [twice_sum(4), inc(1.0), inc_u([1.0, 2.0]).tolist()]
    import numba
    print(json.dumps({"probes": [str(p) for p in probes], "loaded_by_probes": loaded_by_probes, "values": values,
                      "real": type(inc.build()).__name__, "ufunc": type(inc_u.build()).__name__,
                      "prange": nb.prange is numba.prange, "pickled": pickle.loads(pickle.dumps(inc)) is inc}))
    """)
    assert not out["loaded_by_probes"], out["probes"]
    assert out["probes"][1] == "x + 1." and out["probes"][2] == "inc"
    assert out["values"] == [2.0 * (1 + 2 + 3 + 4), 2.0, [2.0, 3.0]]
    assert out["real"] == "CPUDispatcher" and out["ufunc"] != "LazyDispatcher" and out["prange"] and out["pickled"]


def test_gymnasium_registration_in_either_order_without_importing_it():
    code = """
    import json, sys
    order = sys.argv[1]
    if order == "gymnasium-first":
        import gymnasium, pbrlab
    elif order == "pbrlab-first":
        import pbrlab
        before = "gymnasium" in sys.modules
        import gymnasium
        assert not before
    else:  # the module:env-id form, pbrlab not imported beforehand
        import gymnasium
        env = gymnasium.make("pbrlab:pbrlab/PBR-v0")
    spec = gymnasium.spec("pbrlab/PBR-v0")
    out = {"entry": spec.entry_point, "vector": spec.vector_entry_point,
           "loader": type(sys.modules["gymnasium"].__spec__.loader).__module__}
    if order == "pbrlab-first":  # the README's use, the registration having waited for gymnasium
        env = gymnasium.make("pbrlab/PBR-v0", reward="productivity")
        obs, _ = env.reset(seed=0)
        out["obs"] = len(obs)
        out["step"] = bool(env.step(env.action_space.sample())[0] is not None)
    print(json.dumps(out))
    """
    for order in ("gymnasium-first", "pbrlab-first", "module-form"):
        out = child(code, order)
        assert out["entry"] == "pbrlab.interop.gym:PBREnv", (order, out)
        assert out["vector"] == "pbrlab.interop.gym_vector:PBRVectorEnv", (order, out)
        assert out["loader"] != "pbrlab.registration", "gymnasium's module kept the hook's loader"
        if order == "pbrlab-first":
            assert out["obs"] >= 1 and out["step"]


def test_lazy_names_of_the_package():
    out = child("""
    import json, sys
    import pbrlab.simulate  # the module first: pbrlab.simulate must stay the function
    import pbrlab
    from pbrlab import simulate
    names = {n: getattr(pbrlab, n).__module__ for n in pbrlab.__all__}
    try:
        pbrlab.no_such_name
        missing = "no error"
    except AttributeError as exc:
        missing = str(exc)
    print(json.dumps({"simulate": [type(pbrlab.simulate).__name__, simulate is pbrlab.simulate],
                      "names": names, "models": type(pbrlab.models).__name__, "missing": missing,
                      "dir": sorted(set(pbrlab.__all__) - set(dir(pbrlab)))}))
    """)
    assert out["simulate"] == ["function", True]
    assert all(mod.startswith("pbrlab.") for mod in out["names"].values()), out["names"]
    assert out["models"] == "module" and "no_such_name" in out["missing"] and out["dir"] == []


def test_type_checking_imports_of_the_package_match_its_lazy_names():
    """pbrlab/__init__'s imports under TYPE_CHECKING (what import-linter and type checkers see) are its _NAMES."""
    import ast

    import pbrlab

    tree = ast.parse((ROOT / "pbrlab" / "__init__.py").read_text())
    block = next(n for n in tree.body if isinstance(n, ast.If) and getattr(n.test, "id", "") == "TYPE_CHECKING")
    static = {a.name: node.module for node in block.body if isinstance(node, ast.ImportFrom) for a in node.names}
    assert static == pbrlab._NAMES


def test_no_module_of_pbrlab_imports_numba_at_import_time():
    """Every module-level numba import goes through pbrlab.jit (``python tools/lazy_numba.py`` converts new ones)."""
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "lazy_numba.py"), "--check"], capture_output=True,
                       text=True, timeout=CHILD_TIMEOUT, cwd=ROOT)
    assert r.returncode == 0, f"run `python tools/lazy_numba.py`:\n{r.stdout}"


@pytest.mark.parametrize("line, depth, converted", [
    ("import numba as nb\n", 1, "from .. import jit as nb\n"),
    ("import numba as nb\n", 0, "from . import jit as nb\n"),
    ("import numba\n", 1, "from .. import jit as numba\n"),
    ("import numba as nb  # compiled\n", 2, "from ... import jit as nb  # compiled\n"),
    ("def f():\n    import numba\n", 0, "def f():\n    import numba\n"),  # in a function: numba is needed by then
    ("import numbagg\n", 0, "import numbagg\n"),
])
def test_the_conversion_script(line, depth, converted):
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import lazy_numba
    finally:
        sys.path.remove(str(ROOT / "tools"))
    new, left = lazy_numba.convert(line, depth)
    assert new == converted
    assert left == (["2: import numba"] if "def f" in line else [])


def test_bench_startup_stages_of_the_first_simulate(tmp_path):
    """The stages child of benchmarks/bench_startup.py: every stage there, the command compiles nothing (warm)."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import bench_startup
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    subprocess.run([sys.executable, "-m", "pbrlab", "simulate", "light-step", "--out", str(tmp_path / "warm")],
                   cwd=ROOT, capture_output=True, timeout=CHILD_TIMEOUT, check=True)  # the compile cache, warm
    out = child(bench_startup.STAGES, str(tmp_path))
    names = [name for name, _, _ in out["stages"]]
    assert len(names) == 6 and names[1] == "import numba" and names[4].startswith("the command")
    assert all(wall >= 0 and cpu >= 0 for _, wall, cpu in out["stages"])
    assert out["loaded"] >= 1 and out["misses"] == 0, out
