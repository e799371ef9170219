"""The import contracts of .importlinter, and the one rule import-linter cannot say: no `_private` name across packages.

Each contract is shown to fail when the import it forbids is added: the package is copied to a
temporary folder, one import is appended to one module of the copy (absolute, relative, lazy in
a function, under TYPE_CHECKING, or through a package ``__init__``), and ``lint-imports`` is run on
the copy (its folder first on PYTHONPATH and as the working directory). The test asserts that the
contract is reported broken *at the injected line*, so it holds whether or not the rest of the
tree keeps the contracts.
"""

from __future__ import annotations

import ast
import configparser
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / ".importlinter"
MARK = "# injected"


def _lint_imports() -> str:
    exe = Path(sys.executable).with_name("lint-imports")
    found = str(exe) if exe.exists() else shutil.which("lint-imports")
    if found is None:
        pytest.fail("lint-imports not found: install the test extras (pip install -e '.[test]')")
    return found


def contract_names() -> dict[str, str]:
    """Contract key (``importlinter:contract:KEY``) -> its name, from .importlinter."""
    cp = configparser.ConfigParser()
    cp.read(CONFIG, encoding="utf-8")
    return {s.split(":", 2)[2]: cp[s]["name"] for s in cp.sections() if s.startswith("importlinter:contract:")}


def lint(tree: Path) -> tuple[int, str]:
    """Run lint-imports in ``tree`` on the package found there; (exit status, output)."""
    env = {**os.environ, "PYTHONPATH": str(tree), "COLUMNS": "400", "NO_COLOR": "1"}
    r = subprocess.run([_lint_imports(), "--no-cache"], cwd=tree, env=env, capture_output=True, text=True,
                       timeout=300)
    return r.returncode, r.stdout + r.stderr


def report(output: str) -> dict[str, tuple[str, str]]:
    """Contract name -> (KEPT or BROKEN, the text of its section under "Broken contracts")."""
    names = contract_names().values()
    status = {}
    for name in names:
        m = re.search(rf"^{re.escape(name)} (KEPT|BROKEN)\b", output, re.M)
        status[name] = m.group(1) if m else "MISSING"
    heads = sorted((m.start(), m.end(), n) for n in names
                   for m in re.finditer(rf"^{re.escape(n)}\n-{{{len(n)}}}\n", output, re.M))
    sections = {n: output[end:(heads[i + 1][0] if i + 1 < len(heads) else len(output))]
                for i, (_, end, n) in enumerate(heads)}
    return {n: (status[n], sections.get(n, "")) for n in names}


def copy_tree(dest: Path) -> Path:
    """The package and .importlinter copied to ``dest`` (no caches)."""
    shutil.copytree(ROOT / "pbrlab", dest / "pbrlab", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy2(CONFIG, dest / ".importlinter")
    return dest


def inject(tree: Path, module: str, code: str) -> int:
    """Append ``code`` to a module of the copy (created if missing); the line number of its MARK line."""
    path = tree / module
    path.parent.mkdir(parents=True, exist_ok=True)
    old = path.read_text(encoding="utf-8") if path.exists() else ""
    new = old + ("" if old.endswith("\n") or not old else "\n") + "\n" + code.strip("\n") + "\n"
    path.write_text(new, encoding="utf-8")
    return next(i for i, line in enumerate(new.splitlines(), 1) if line.rstrip().endswith(MARK))


def test_real_tree_keeps_every_contract():
    """The tree as it is keeps every contract (fails until issue 8's layout has landed)."""
    rc, out = lint(ROOT)
    broken = [n for n, (s, _) in report(out).items() if s != "KEPT"]
    assert rc == 0 and not broken, f"contracts not kept: {broken}\n{out}"


@dataclass(frozen=True)
class Case:
    contract: str  # key in .importlinter
    module: str  # file of the copy the import goes into
    code: str  # the code appended; its import line ends with MARK
    expect: str  # importer -> imported as lint-imports reports the injected import
    extra: tuple[str, str] | None = None  # (file, code) written first: the other end of a cycle


CASES = {
    # an import that points up (absolute, relative, lazy, under TYPE_CHECKING, through pbrlab/__init__)
    "layers, absolute": Case("layers", "pbrlab/control/pi.py", f"import pbrlab.registry  {MARK}",
                             "pbrlab.control.pi -> pbrlab.registry"),
    "layers, relative": Case("layers", "pbrlab/metrics.py", f"from .batch import simulate_batch  {MARK}",
                             "pbrlab.metrics -> pbrlab.batch"),
    "layers, lazy": Case("layers", "pbrlab/scenarios.py", f"def _f():\n    from .simulate import simulate  {MARK}\n",
                         "pbrlab.scenarios -> pbrlab.simulate"),
    "layers, TYPE_CHECKING": Case("layers", "pbrlab/sweep/store.py",
                                  f"from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                                  f"    from ..study import paper  {MARK}\n",
                                  "pbrlab.sweep.store -> pbrlab.study.paper"),
    "layers, through pbrlab/__init__": Case("layers", "pbrlab/control/pi.py", f"from .. import simulate_many  {MARK}",
                                            "pbrlab.control.pi -> pbrlab"),
    "layers, independent siblings": Case("layers", "pbrlab/sampling.py", f"from .models import X_MAX  {MARK}",
                                         "pbrlab.sampling -> pbrlab.models"),
    # a cycle inside a package (with a new module that imports the one injected into)
    "acyclic, relative": Case("acyclic", "pbrlab/models/params.py", f"from . import cyc  {MARK}",
                              "No cycles are allowed in pbrlab.models.",
                              extra=("pbrlab/models/cyc.py", "from . import params")),
    "acyclic, absolute": Case("acyclic", "pbrlab/sweep/store.py", f"import pbrlab.sweep.cyc  {MARK}",
                              "No cycles are allowed in pbrlab.sweep.",
                              extra=("pbrlab/sweep/cyc.py", "import pbrlab.sweep.store")),
    # models importing the rest of pbrlab
    "models, absolute": Case("models", "pbrlab/models/takache.py", f"import pbrlab.registry  {MARK}",
                             "pbrlab.models.takache -> pbrlab.registry"),
    "models, relative": Case("models", "pbrlab/models/light.py", f"from ..sampling import check_Ts  {MARK}",
                             "pbrlab.models.light -> pbrlab.sampling"),
    "models, lazy": Case("models", "pbrlab/models/simplified.py",
                         f"def _f():\n    from pbrlab.control import base  {MARK}\n",
                         "pbrlab.models.simplified -> pbrlab.control.base"),
    "models, through pbrlab/__init__": Case("models", "pbrlab/models/params.py", f"from .. import Bounds  {MARK}",
                                            "pbrlab.models.params -> pbrlab"),
    # the model-free controller reaching a model
    "model-free, relative": Case("model-free", "pbrlab/control/model_free.py",
                                 f"from ..models import TakacheModel  {MARK}",
                                 "pbrlab.control.model_free -> pbrlab.models"),
    "model-free, absolute": Case("model-free", "pbrlab/control/model_free.py", f"import pbrlab.models.takache  {MARK}",
                                 "pbrlab.control.model_free -> pbrlab.models.takache"),
    "model-free, lazy": Case("model-free", "pbrlab/control/model_free.py",
                             f"def _f():\n    from pbrlab.models.simplified import SimplifiedModel  {MARK}\n",
                             "pbrlab.control.model_free -> pbrlab.models.simplified"),
    "model-free, the setpoint map": Case("model-free", "pbrlab/control/model_free.py",
                                         f"from ..setpoint import optimal_setpoint  {MARK}",
                                         "pbrlab.control.model_free -> pbrlab.setpoint"),
    "model-free, through a sibling": Case("model-free", "pbrlab/control/model_free.py",
                                          f"from .linearizing import LinearizingController  {MARK}",
                                          "pbrlab.control.model_free -> pbrlab.control.linearizing"),
    "model-free, through control/__init__ (relative)": Case("model-free", "pbrlab/control/model_free.py",
                                                            f"from . import Bounds  {MARK}",
                                                            "pbrlab.control.model_free -> pbrlab.control"),
    "model-free, through control/__init__ (absolute)": Case("model-free", "pbrlab/control/model_free.py",
                                                            f"from pbrlab.control import Sample  {MARK}",
                                                            "pbrlab.control.model_free -> pbrlab.control"),
    "model-free, through pbrlab/__init__": Case("model-free", "pbrlab/control/model_free.py",
                                                f"from .. import Sample  {MARK}",
                                                "pbrlab.control.model_free -> pbrlab"),
    # matplotlib below report (an external package has no relative form)
    "matplotlib, absolute": Case("matplotlib", "pbrlab/metrics.py", f"import matplotlib.pyplot as plt  {MARK}",
                                 "pbrlab.metrics -> matplotlib"),
    "matplotlib, lazy from-import": Case("matplotlib", "pbrlab/study/paper.py",
                                         f"def _f():\n    from matplotlib import pyplot  {MARK}\n",
                                         "pbrlab.study.paper -> matplotlib"),
    "matplotlib, in pbrlab/__init__": Case("matplotlib", "pbrlab/__init__.py", f"import matplotlib  {MARK}",
                                           "pbrlab -> matplotlib"),
    "matplotlib, in a new module": Case("matplotlib", "pbrlab/sweep/plots.py",
                                        f"from matplotlib.figure import Figure  {MARK}",
                                        "pbrlab.sweep.plots -> matplotlib"),
}


@pytest.mark.parametrize("name", list(CASES))
def test_contract_breaks_on_the_import_it_forbids(name, tmp_path):
    case = CASES[name]
    contract = contract_names()[case.contract]
    tree = copy_tree(tmp_path)
    if case.extra:
        (tree / case.extra[0]).write_text(case.extra[1] + "\n", encoding="utf-8")
    line = inject(tree, case.module, case.code)
    rc, out = lint(tree)
    status, section = report(out)[contract]
    assert rc != 0 and status == "BROKEN", f"{contract!r} not reported broken by {case.code!r}:\n{out}"
    if case.expect.startswith("No cycles"):  # acyclic_siblings names packages and edges, not lines
        assert case.expect in section, section
    else:
        at = rf"\((?:l\.\d+, )*l\.{line}(?:, l\.\d+)*\)"  # (l.N) or (l.M, l.N, ...)
        assert re.search(rf"{re.escape(case.expect)} {at}", section), f"no '{case.expect} (l.{line})' in:\n{section}"


def test_a_module_outside_every_layer_breaks_the_layers(tmp_path):
    tree = copy_tree(tmp_path)
    inject(tree, "pbrlab/extra.py", f"X = 1  {MARK}")
    rc, out = lint(tree)
    status, section = report(out)[contract_names()["layers"]]
    assert rc != 0 and status == "BROKEN" and "pbrlab.extra" in section, out


def test_the_copy_is_what_gets_linted(tmp_path):
    """Without an injection, the copy gives the statuses of the real tree (the copy, not the install, is linted)."""
    tree = copy_tree(tmp_path)
    assert {n: s for n, (s, _) in report(lint(tree)[1]).items()} == \
        {n: s for n, (s, _) in report(lint(ROOT)[1]).items()}


# -- no `_private` name across packages ------------------------------------------------------------------


def _private_owner(dotted: str) -> list[str] | None:
    """The module or package holding the first `_private` component of ``dotted``; None if none is private."""
    parts = dotted.split(".")
    for i, p in enumerate(parts[1:], 1):
        if p.startswith("_") and not (p.startswith("__") and p.endswith("__")):
            return parts[:i]
    return None


def private_name_imports(tree: Path, package: str = "pbrlab") -> list[str]:
    """Every use of a `_private` name of another package of ``package`` (imports and attribute access), one line each.

    The owner of a private name is the module or package that holds it; a module may use it only if it
    lies inside the owner's package (``pbrlab.X`` for anything under ``pbrlab/X``, pbrlab itself for
    ``pbrlab._x``). So ``pbrlab.batch.engine`` may import ``pbrlab.batch._kernel``, but
    ``pbrlab.sweep`` may not, and ``pbrlab.simulate._helper`` belongs to ``pbrlab.simulate`` alone.
    """
    out = []
    for path in sorted((tree / package).rglob("*.py")):
        rel = path.relative_to(tree).with_suffix("")
        mod = list(rel.parts[:-1]) if rel.name == "__init__" else list(rel.parts)
        pkg = mod if rel.name == "__init__" else mod[:-1]
        bound: dict[str, str] = {}  # local name -> dotted name of what it refers to in the package

        def check(dotted: str, lineno: int, mod=mod, path=path) -> None:
            owner = _private_owner(dotted)
            if owner is None:
                return
            unit = owner[:2]  # pbrlab itself, or the subpackage or top-level module that holds the name
            if mod[:len(unit)] != unit:
                out.append(f"{path.relative_to(tree)}:{lineno}: {'.'.join(mod)} uses {dotted} "
                           f"(private to {'.'.join(unit)})")

        tree_ = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree_):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] == package:
                        check(a.name, node.lineno)
                        bound[a.asname or package] = a.name if a.asname else package
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = pkg[:len(pkg) - (node.level - 1)] + (node.module.split(".") if node.module else [])
                else:
                    base = node.module.split(".") if node.module else []
                if not base or base[0] != package:
                    continue
                for a in node.names:
                    if a.name == "*":
                        continue
                    full = ".".join([*base, a.name])
                    check(full, node.lineno)
                    bound[a.asname or a.name] = full
        for node in ast.walk(tree_):  # attribute access on what was imported: S._helper, pbrlab.simulate._x
            if isinstance(node, ast.Attribute):
                chain, v = [node.attr], node.value
                while isinstance(v, ast.Attribute):
                    chain.insert(0, v.attr)
                    v = v.value
                if isinstance(v, ast.Name) and v.id in bound:
                    check(".".join([bound[v.id], *chain]), node.lineno)
    return sorted(set(out))


def test_no_private_name_is_used_across_packages():
    """No module of pbrlab uses a `_private` name of another package (fails until issue 8's layout has landed)."""
    found = private_name_imports(ROOT)
    assert not found, "private names used across packages:\n" + "\n".join(found)


PRIVATE_CASES = {
    "from-import, relative": ("pbrlab/metrics.py", f"from .simulate import _rk4  {MARK}", True),
    "private module, relative": ("pbrlab/sweep/runner.py", f"from ..batch import _kernel  {MARK}", True),
    "private module, absolute": ("pbrlab/study/paper.py", f"import pbrlab.batch._kernel  {MARK}", True),
    "a name in a private module": ("pbrlab/cli.py", f"from pbrlab.models._state import X_MAX  {MARK}", True),
    "attribute of a module alias": ("pbrlab/reference.py",
                                    f"from . import simulate as S\nS._sampling_grid(None, 0.1)  {MARK}", True),
    "attribute through the package": ("pbrlab/io.py", f"import pbrlab.simulate\npbrlab.simulate._rk4  {MARK}", True),
    "within its own package": ("pbrlab/batch/engine.py", f"from . import _kernel  {MARK}", False),
    "within its own package, deeper": ("pbrlab/models/takache.py", f"from .domain import _check  {MARK}", False),
    "a dunder is public": ("pbrlab/sweep/store.py", f"from .. import __version__  {MARK}", False),
}


@pytest.fixture(scope="module")
def private_in_a_copy(tmp_path_factory) -> set[str]:
    """What the rule finds in a copy of the tree before any injection: every copy_tree copy is the same files."""
    return set(private_name_imports(copy_tree(tmp_path_factory.mktemp("pristine"))))


@pytest.mark.parametrize("name", list(PRIVATE_CASES))
def test_private_rule_catches_each_form(name, tmp_path, private_in_a_copy):
    module, code, forbidden = PRIVATE_CASES[name]
    tree = copy_tree(tmp_path)
    before = private_in_a_copy
    line = inject(tree, module, code)
    new = set(private_name_imports(tree)) - before
    if forbidden:
        assert len(new) == 1 and next(iter(new)).startswith(f"{module}:{line}:"), (new, code)
    else:
        assert new == set(), (new, code)


# -- .importlinter names no file outside the repository ------------------------------------------------


def paths_outside(config: Path, root: Path) -> list[str]:
    """Every value token of ``config`` that names a file or folder outside ``root`` (absolute, ``~``, or ``..``)."""
    cp = configparser.ConfigParser()
    cp.read(config, encoding="utf-8")
    out = []
    for section in cp.sections():
        for key, value in cp[section].items():
            for token in re.split(r"[\s,]+", value):
                if "/" not in token and "\\" not in token and not token.startswith("~"):
                    continue  # a module name, a contract name's word, a keyword
                p = Path(token).expanduser()
                if p.is_absolute() or not (root / p).resolve().is_relative_to(root.resolve()):
                    out.append(f"[{section}] {key}: {token}")
    return out


def test_importlinter_names_no_file_outside_the_repo():
    assert paths_outside(CONFIG, ROOT) == []


def test_a_path_outside_the_repo_is_found(tmp_path):
    """The check above sees an absolute path, a home-relative one and one that climbs out."""
    cfg = tmp_path / ".importlinter"
    cfg.write_text("[importlinter]\nroot_package = pbrlab\ncache_dir = /var/cache/il\n"
                   "[importlinter:contract:x]\nname = x\nsource_modules = ~/a ../b c/d\n", encoding="utf-8")
    assert paths_outside(cfg, tmp_path) == ["[importlinter] cache_dir: /var/cache/il",
                                            "[importlinter:contract:x] source_modules: ~/a",
                                            "[importlinter:contract:x] source_modules: ../b"]
