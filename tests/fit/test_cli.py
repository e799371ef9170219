"""`pbrlab fit`: bad inputs (exit 2, one line, nothing written), the output folder and its page (on a stand-in
FitResult of the shared API, then on a real fit end to end), the printed summary equal to summary.json."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from pbrlab.cli import main
from pbrlab.fit.experiment import Experiment
from pbrlab.models import PlantParams
from pbrlab.report.fit import FILES, NOT_IDENTIFIABLE, text_table, write_fit

pytest.importorskip("casadi")


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


def write_csv(path: Path, e: Experiment) -> Path:
    """An experiment as the CSV a lab would write (t, y, D, q0; an empty y where no sample)."""
    D, q0 = np.append(e.D, e.D[-1]), np.append(e.q0, e.q0[-1])
    rows = ["t,y,D,q0"] + [f"{t!r},{'' if math.isnan(y) else repr(y)},{d!r},{q!r}"
                           for t, y, d, q in zip(e.t.tolist(), e.y.tolist(), D.tolist(), q0.tolist())]
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.fixture
def data(tmp_path) -> Path:
    k = np.arange(41)
    X = 0.3 + 0.1 * (1 - np.exp(-k / 15))
    e = Experiment(t0=0.0, Ts=0.1, y=X * (1 + 0.01 * np.sin(k)), D=np.full(40, 0.05), q0=np.full(40, 600.0))
    return write_csv(tmp_path / "run.csv", e)


BAD = {  # arguments after DATA -> what the one line names
    ("--params", "K,Kx"): "unknown parameter 'Kx'",
    ("--params", "K,K"): "named twice",
    ("--params", "K", "--model", "simplified"): "unknown parameter 'K' of the simplified model",
    ("--params", "K", "--bounds", "K=130:240"): "excludes the start K = 120",
    ("--params", "K", "--bounds", "K=0:240"): "0 < LOW < HIGH",
    ("--params", "K", "--bounds", "K=60"): "NAME=LOW:HIGH",
    ("--params", "K", "--bounds", "Phi=1e-9:1e-6"): "'Phi' is not a fitted parameter",
    ("--params", "K", "--bounds", "K=60:inf"): "finite",
    ("--params", "K", "--starts", "0"): "--starts",
    ("--params", "K", "--seed", "-3"): "seed",
}


@pytest.mark.parametrize("args", list(BAD))
def test_bad_values_are_one_line_and_nothing_is_written(tmp_path, data, capsys, args):
    out = tmp_path / "out"
    rc, stdout, err = run(["fit", str(data), *args, "--out", str(out)], capsys)
    assert rc == 2 and stdout == "" and err.count("\n") == 1 and err.startswith("pbrlab: error: "), err
    assert BAD[args] in err, err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["run.csv"]


def test_bad_data_and_too_short_data(tmp_path, data, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,y,D,q0\n0,0.3,0.1,600\n0.1,0.3,-1,600\n")
    short = tmp_path / "short.csv"
    short.write_text("t,y,D,q0\n0,0.3,0.1,600\n0.1,0.31,0.1,600\n0.2,0.32,0.1,600\n0.3,0.33,0.1,600\n")
    for files, part in (([bad], "bad.csv: row 3, column D"), ([data, tmp_path / "none.csv"], "none.csv"),
                        ([short], "too short: 4 good sample(s) in 1 experiment(s) for 4 unknowns")):
        out = tmp_path / "out"
        rc, stdout, err = run(["fit", *map(str, files), "--params", "K,Phi", "--out", str(out)], capsys)
        assert rc == 2 and err.count("\n") == 1 and part in err, err
        assert not out.exists()


def test_missing_casadi_is_the_extras_advice(tmp_path, data, capsys, monkeypatch):
    for name in [m for m in sys.modules if m.startswith("pbrlab.fit.") and m != "pbrlab.fit.experiment"]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "casadi", None)  # `import casadi` raises ModuleNotFoundError
    rc, _, err = run(["fit", str(data), "--params", "K", "--out", str(tmp_path / "out")], capsys)
    assert rc == 2 and "pip install 'pbrlab[optimal]'" in err and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()


@dataclasses.dataclass(frozen=True)
class StandIn:
    """A FitResult of the shared API (pbrlab/fit: estimate.FitResult's fields), its numbers made up: the report
    only draws and writes them, so its test needs no fit."""

    model: str = "takache"
    names: tuple[str, ...] = ("K", "Phi")
    values: dict = dataclasses.field(default_factory=lambda: {"K": 150.0, "Phi": 8.1e-8})
    params: PlantParams = PlantParams(K=150.0, Phi=8.1e-8)
    sigma: float = 0.0102
    X0: tuple[float, ...] = (0.31,)
    objective: float = -123.456
    starts: list = dataclasses.field(default_factory=lambda: [(-123.456, {"K": 150.0, "Phi": 8.1e-8}),
                                                              (-120.0, {"K": 90.0, "Phi": 1.2e-7})])
    se: dict = dataclasses.field(default_factory=lambda: {"K": 12.5, "Phi": 9.0e-9})
    corr: np.ndarray = dataclasses.field(default_factory=lambda: np.array([[1.0, -0.97], [-0.97, 1.0]]))
    intervals: dict = dataclasses.field(default_factory=lambda: {"K": (130.0, 175.0), "Phi": None})
    identifiable: dict = dataclasses.field(default_factory=lambda: {"K": True, "Phi": False})
    profiles: dict = dataclasses.field(default_factory=lambda: {
        "K": (np.linspace(100, 200, 9), -123.456 + ((np.linspace(100, 200, 9) - 150) / 20) ** 2),
        "Phi": (np.geomspace(6e-8, 1e-7, 7), np.full(7, -123.0))})
    threshold: float = -123.456 + 1.92
    residuals: list = dataclasses.field(default_factory=lambda: [np.sin(np.arange(41.0))])
    autocorrelation: list = dataclasses.field(default_factory=lambda: [np.r_[1.0, 0.1 * np.ones(20)]])
    predicted: list = dataclasses.field(default_factory=lambda: [0.3 + 0.1 * (1 - np.exp(-np.arange(41) / 15))])
    experiments: tuple[str, ...] = ("run.csv",)
    bounds: dict = dataclasses.field(default_factory=lambda: {"K": (60.0, 240.0), "Phi": (4e-8, 1e-7)})

    def to_dict(self) -> dict:
        return {"model": self.model, "values": self.values, "sigma": self.sigma}


def numbers(table: str) -> dict[str, list[str]]:
    """The printed table's rows by their first cell (columns split on runs of two spaces)."""
    import re

    rows = [re.split(r"\s{2,}", line.strip()) for line in table.splitlines()[2:]]
    return {r[0]: r[1:] for r in rows}


def test_output_folder_of_a_fit(tmp_path, data):
    from pbrlab.fit.data import read_experiment
    from pbrlab.modelfile import read_model

    r = StandIn()
    out = write_fit(tmp_path / "out", r, [read_experiment(data)], [data])
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == sorted(FILES)
    s = json.loads((out / "summary.json").read_text())
    printed = numbers(text_table(r))
    for row in s["summary"]:
        cells = printed[row["parameter"]]
        assert float(cells[0]) == float(f"{row['value']:.6g}") and float(cells[2]) == float(f"{row['se']:.6g}")
        if row["interval"] is None:
            assert cells[3] == NOT_IDENTIFIABLE and not row["identifiable"]
        else:
            assert cells[3] == f"[{row['interval'][0]:.6g}, {row['interval'][1]:.6g}]"
    assert float(printed["sigma"][0]) == float(f"{s['sigma']:.6g}")
    assert float(printed["objective"][0]) == float(f"{s['objective']:.6g}")
    mf = read_model(out / "model.toml")
    assert mf.params == r.params and mf.intervals == {"K": (130.0, 175.0)}  # Phi: no interval it does not have
    assert mf.fit["data"] == ["run.csv"] and mf.fit["not_identifiable"] == ["Phi"]
    page = (out / "fit.html").read_text()
    assert NOT_IDENTIFIABLE in page and "thin ridge" in page and "K and Phi (-0.970)" in page
    for png in ("fit.png", "profiles.png", "residuals.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
