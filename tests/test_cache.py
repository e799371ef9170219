"""numba's compile cache from a read-only install (issue 8).

The package is copied as a non-editable install lays it out (the ``pbrlab`` folder alone) and made
read-only; fresh interpreters import it from there and compile one kernel, twice. The first one
compiles, the second must load what the first stored. Where the cache goes:

* home writable: numba's user-wide cache, ``$HOME/.cache/numba`` (numba's own fallback);
* home not writable either: :data:`pbrlab.numba_cache.FALLBACK` under the temporary folder, which
  pbrlab sets only then, and only when ``NUMBA_CACHE_DIR`` is unset.

Read-only is enforced for root too: the children then run without the capabilities that let root
write anywhere (``setpriv`` of util-linux). Each child compiles one kernel and the functions that
``import pbrlab`` compiles (a few seconds cold); each is bounded by ``CHILD_TIMEOUT``.
"""

import json
import os
import shutil
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import pbrlab
from pbrlab import TakacheModel

CHILD_TIMEOUT = 60  # s
CHILD = textwrap.dedent("""
    import json, os, sys
    import pbrlab
    from numba.core import config
    from pbrlab import TakacheModel
    from pbrlab.models import kernels
    mu = float(kernels.mu(0.38, 600.0, TakacheModel().packed))
    st = kernels.mu.stats
    try:
        open(os.path.join(sys.argv[1], "probe"), "w").close()
        writable = True
    except OSError:
        writable = False
    print(json.dumps({"file": pbrlab.__file__, "mu": mu, "hits": sum(st.cache_hits.values()),
                      "misses": sum(st.cache_misses.values()), "cache_dir": config.CACHE_DIR,
                      "site_writable": writable}))
""")


def _unprivileged() -> list[str]:
    """Command prefix under which the read-only bits bind this process's children, root included."""
    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    assert setpriv, "running as root: setpriv (util-linux) is needed to drop the capabilities that bypass chmod"
    return [setpriv, "--bounding-set=-dac_override,-dac_read_search,-fowner,-linux_immutable", "--"]


def _read_only_install(tmp_path: Path) -> Path:
    site = tmp_path / "site"
    shutil.copytree(Path(pbrlab.__file__).parent, site / "pbrlab",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc"))
    for p in [site, *site.rglob("*")]:
        p.chmod(p.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
    return site


def _writable_again(site: Path) -> None:
    for p in [site, *site.rglob("*")]:
        p.chmod(p.stat().st_mode | stat.S_IWUSR)


def _child(site: Path, home: Path, tmp: Path, cwd: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME", "PYTHONPATH")}
    env.update(PYTHONPATH=str(site), HOME=str(home), TMPDIR=str(tmp))
    out = subprocess.run([*_unprivileged(), sys.executable, "-c", CHILD, str(site)], env=env, cwd=cwd,
                         capture_output=True, text=True, timeout=CHILD_TIMEOUT)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("home_writable", [True, False], ids=["user-wide cache", "pbrlab fallback"])
def test_read_only_install_compiles_once(tmp_path: Path, home_writable: bool) -> None:
    site = _read_only_install(tmp_path)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    home = tmp_path / "home" if home_writable else site / "home"  # the latter cannot be created
    if home_writable:
        home.mkdir()
    expected_dir = home / ".cache" / "numba" if home_writable else tmp / f"pbrlab-numba-cache-{os.getuid()}"
    mu = float(TakacheModel().specific_growth_rate(0.38, 600.0))  # the same kernel, this tree, in-process
    try:
        first = _child(site, home, tmp, tmp_path)
        second = _child(site, home, tmp, tmp_path)
    finally:
        _writable_again(site)
    assert Path(first["file"]).resolve() == (site / "pbrlab" / "__init__.py").resolve()
    assert not first["site_writable"], "the install was not read-only for the child"
    assert first["mu"] == second["mu"] == mu
    assert first["cache_dir"] == ("" if home_writable else str(expected_dir))
    assert sorted(expected_dir.rglob("kernels.mu-*.nbi")), f"no cache index of kernels.mu under {expected_dir}"
    assert not sorted(site.rglob("*.nbi"))
    assert first["misses"] >= 1 and first["hits"] == 0  # cold: compiled (one entry per signature) and stored
    assert second["misses"] == 0 and second["hits"] >= 1  # warm: loaded from what the first one stored
