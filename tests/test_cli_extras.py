"""The optional stacks as extras (issue 15, item 5): a command whose extra is missing names the `pip install`.

A missing stack is simulated in a fresh interpreter by a ``sys.modules`` entry set to None (Python then
refuses the import as it would for a package that is not installed). The core commands run with every
optional stack missing.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

from pbrlab.cli import EXTRAS, missing_extra

ROOT = Path(__file__).resolve().parents[1]
CHILD_TIMEOUT = 600  # s: a hang guard only
OPTIONAL = tuple(EXTRAS)
CHILD = """
    import contextlib, io, json, os, sys
    blocked, argv = json.loads(sys.argv[1]), json.loads(sys.argv[2])
    for name in blocked:
        sys.modules[name] = None
    from pbrlab.cli import main
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        rc = main(argv)
    print(json.dumps({"rc": rc, "err": err.getvalue(), "out": out.getvalue(),
                      "loaded": sorted(m for m in sys.modules if m.split(".")[0] in blocked and sys.modules[m])}))
"""


def run_without(blocked: tuple[str, ...], argv: list[str], cwd: Path) -> dict:
    """``pbrlab ARGV`` in a fresh interpreter where the modules ``blocked`` cannot be imported."""
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(CHILD), json.dumps(blocked), json.dumps(argv)],
                       capture_output=True, text=True, timeout=CHILD_TIMEOUT, cwd=cwd)
    assert r.returncode == 0, r.stderr[-4000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_every_stack_named_is_an_extra_of_pyproject():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for module, extra in EXTRAS.items():
        assert extra in extras, (module, extra)
        assert any(module in req.lower() for req in extras[extra]), (module, extras[extra])  # dask[distributed]
    assert set(extras["all"][0].partition("[")[2].rstrip("]").split(",")) == set(extras) - {"all", "test"}
    assert "pbrlab[all]" in extras["test"]


@pytest.mark.parametrize("name, extra", [("asyncua", "live"), ("asyncua.crypto.uacrypto", "live"),
                                         ("casadi", "optimal"), ("control", "lti"), ("dask.distributed", "dask")])
def test_the_advice_names_the_extra(name, extra):
    assert missing_extra(ModuleNotFoundError(name=name)).endswith(f"pip install 'pbrlab[{extra}]'")


@pytest.mark.parametrize("name", ["pyarrow", "pbrlab.control", "controlx", None])
def test_a_missing_core_module_is_not_taken_for_an_extra(name):
    assert missing_extra(ModuleNotFoundError(name=name)) is None


@pytest.mark.parametrize("argv, blocked, extra", [
    (["serve-plant", "--endpoint", "opc.tcp://127.0.0.1:0"], ("asyncua",), "live"),
    (["control", "--ticks", "1", "--db", "run.sqlite"], ("asyncua",), "live"),
    (["live", "certs", "--out", "lab"], ("asyncua", "cryptography"), "live"),
    (["dashboard", "run.sqlite"], ("starlette", "uvicorn"), "dashboard"),
    (["study", "economic", "--out", "eco"], ("casadi",), "optimal"),
    (["study", "light", "--out", "li"], ("casadi",), "optimal"),  # its back-light loops: the dynamic optimum
    (["sweep", "examples/small.toml", "--dask", "tcp://127.0.0.1:1", "--out", "sw"], ("dask", "distributed"), "dask"),
])
def test_a_command_whose_extra_is_missing_says_which_install_brings_it(argv, blocked, extra, tmp_path):
    argv = [str(ROOT / a) if a.startswith("examples/") else a for a in argv]
    (tmp_path / "run.sqlite").touch() if argv[0] == "dashboard" else None
    before = sorted(p.name for p in tmp_path.iterdir())
    out = run_without(blocked, argv, tmp_path)
    assert out["rc"] == 2, out
    lines = out["err"].strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pbrlab: error:"), out["err"]
    assert f"pip install 'pbrlab[{extra}]'" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing left behind


def test_core_commands_run_without_any_optional_stack(tmp_path):
    out = run_without(OPTIONAL, ["simulate", "light-step", "--controller", "pi", "--out", "run", "--json"], tmp_path)
    assert out["rc"] == 0, out["err"]
    assert json.loads(out["out"])["washout"] is False and (tmp_path / "run" / "trajectory.csv").is_file()
    out = run_without(OPTIONAL, ["setpoints", "--q0", "500", "--json"], tmp_path)
    assert out["rc"] == 0 and json.loads(out["out"])["rows"][0]["q0"] == 500.0, out["err"]
    assert out["loaded"] == []


def test_the_modules_behind_reproduce_sweep_and_tune_import_without_any_optional_stack():
    """What `pbrlab reproduce` (study, report), `sweep` and `tune` import needs no extra (the README installs -e .)."""
    code = textwrap.dedent("""
        import importlib, json, sys
        for name in json.loads(sys.argv[1]):
            sys.modules[name] = None
        for mod in ("pbrlab.report.reproduce", "pbrlab.study.paper", "pbrlab.study.beyond", "pbrlab.sweep.runner",
                    "pbrlab.report.sweep_figures", "pbrlab.tune", "pbrlab.batch", "pbrlab.cli"):
            importlib.import_module(mod)
        print(json.dumps("ok"))
    """)
    r = subprocess.run([sys.executable, "-c", code, json.dumps(OPTIONAL)], capture_output=True, text=True,
                       timeout=CHILD_TIMEOUT, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-4000:]
