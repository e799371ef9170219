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

pytest.importorskip("casadi")  # the fit's extra (pbrlab[optimal]); its absence is tested by hiding it

from pbrlab.cli import main  # noqa: E402
from pbrlab.fit.estimate import FitResult  # noqa: E402
from pbrlab.fit.experiment import Experiment  # noqa: E402
from pbrlab.fit.uncertainty import THRESHOLD  # noqa: E402
from pbrlab.models import PlantParams  # noqa: E402
from pbrlab.report.fit import FILES, NOT_IDENTIFIABLE, NOT_PROFILED, text_table, write_fit  # noqa: E402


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
    ("--params", "K", "--bounds", "K=130:240"): "exclude the start K = 120",
    ("--params", "K", "--bounds", "K=0:240"): "must be > 0",
    ("--params", "K", "--bounds", "K=240:60"): "low < high",
    ("--params", "K", "--bounds", "K=60"): "NAME=LOW:HIGH",
    ("--params", "K", "--bounds", "Phi=1e-9:1e-6"): "'Phi' is not a fitted parameter",
    ("--params", "K", "--bounds", "K=60:inf"): "finite",
    ("--params", "K", "--starts", "0"): "starts must be",  # fit()'s rule, the one place (1 to MAX_STARTS)
    ("--params", "K", "--starts", "1001"): "starts must be",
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
                        ([short], "too short: 4 finite samples for 2 parameters")):
        out = tmp_path / "out"
        rc, stdout, err = run(["fit", *map(str, files), "--params", "K,Phi", "--out", str(out)], capsys)
        assert rc == 2 and err.count("\n") == 1 and part in err, err
        assert not out.exists()


def test_no_start_converging_is_one_line(tmp_path, data, capsys):
    """D = 1e300 h^-1 (allowed by the reader: finite, >= 0): IPOPT meets an invalid number at every start, fit()
    raises RuntimeError; the CLI prints it as its one line, exit 2, nothing written."""
    huge = tmp_path / "huge.csv"
    huge.write_text(data.read_text().replace(",0.05,", ",1e300,"))
    out = tmp_path / "out"
    rc, stdout, err = run(["fit", str(huge), "--params", "K", "--starts", "1", "--no-profiles", "--out", str(out)],
                          capsys)
    lines = [line for line in err.splitlines() if not line.startswith("start ")]
    assert rc == 2 and stdout == "" and lines == [lines[0]] and lines[0].startswith("pbrlab: error: fit: no start")
    assert not out.exists()


@pytest.mark.parametrize("where", ["holds", "is"])
def test_out_that_holds_or_is_the_data_is_refused(tmp_path, data, capsys, where):
    """--out replaces an earlier pbrlab output whole: one that holds a DATA file (a simulate output's
    trajectory.csv) would delete it. One line, exit 2, the data untouched; --out naming the file itself likewise."""
    from pbrlab.io import MARKER

    if where == "holds":  # an earlier pbrlab output folder with the data in it
        (tmp_path / MARKER).write_text("")
    before = data.read_bytes()
    out = tmp_path if where == "holds" else data
    rc, stdout, err = run(["fit", str(data), "--params", "K", "--no-profiles", "--out", str(out)], capsys)
    assert rc == 2 and stdout == "" and err.count("\n") == 1 and "the data file" in err, err
    assert data.read_bytes() == before


def test_no_casadi_warning_on_stderr(tmp_path, data, capfd):
    """Bounds so wide that IPOPT tries points where the model gives NaN: its own business, no CasADi WARNING line."""
    rc = main(["fit", str(data), "--params", "K", "--no-profiles", "--bounds", "K=1e-300:1e300"])
    err = capfd.readouterr().err
    assert rc in (0, 2) and "WARNING" not in err and "nlp_grad_f" not in err, err


@pytest.mark.slow
def test_noise_free_data_fit_at_the_noise_floor(tmp_path, capsys):
    """Noise-free data of the very plant (config fit.sigma_min = 1e-6 bounds the likelihood): the fit converges,
    sigma is the floor and the estimates are the truth (the simulator's parameters) to within 1e-4."""
    from pbrlab.fit.synthetic import simulated_experiment
    from pbrlab.models import TakacheModel

    truth = dataclasses.replace(PlantParams(), K=1.3 * PlantParams().K, J_resp=1.2 * PlantParams().J_resp)
    D = np.repeat([0.02, 0.06, 0.03, 0.08], 20)
    q0 = np.tile(np.repeat([250.0, 1000.0], 10), 4)
    e = simulated_experiment(D, q0, 0.3, plant=TakacheModel(truth), Ts=0.1, noise=0.0, seed=0)
    out = tmp_path / "out"
    rc, stdout, err = run(["fit", str(write_csv(tmp_path / "exact.csv", e)), "--params", "K,J_resp", "--starts", "2",
                           "--no-profiles", "--out", str(out)], capsys)
    assert rc == 0, err
    s = json.loads((out / "summary.json").read_text())
    assert s["sigma"] == pytest.approx(1e-6, rel=0.01)
    values = {row["parameter"]: row["value"] for row in s["summary"]}
    assert values["K"] == pytest.approx(truth.K, rel=1e-4) and values["J_resp"] == pytest.approx(truth.J_resp, rel=1e-4)


def test_data_hashed_before_the_fit(tmp_path, data, capsys, monkeypatch):
    """A data file that grows during the fit (a historian still written): model.toml records the sha256 of the bytes
    that were read (hashlib of them), the path as given and the base name."""
    import hashlib

    import pbrlab.fit.estimate as estimate
    from pbrlab.modelfile import read_model

    digest = hashlib.sha256(data.read_bytes()).hexdigest()
    real_fit = estimate.fit

    def growing(*a, **kw):
        with open(data, "a") as fh:
            fh.write("4.1,0.4,0.05,600\n")
        return real_fit(*a, **kw)

    monkeypatch.setattr(estimate, "fit", growing)
    out = tmp_path / "out"
    rc, _, err = run(["fit", str(data), "--params", "K", "--starts", "1", "--no-profiles", "--out", str(out)], capsys)
    assert rc == 0, err
    mf = read_model(out / "model.toml")
    assert mf.fit["sha256"] == [digest] and mf.fit["paths"] == [str(data)] and mf.fit["data"] == ["run.csv"]
    assert json.loads((out / "summary.json").read_text())["data"][0]["sha256"] == digest


def test_missing_casadi_is_the_extras_advice(tmp_path, data, capsys, monkeypatch):
    for name in [m for m in sys.modules if m.startswith("pbrlab.fit.") and m != "pbrlab.fit.experiment"]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "casadi", None)  # `import casadi` raises ModuleNotFoundError
    rc, _, err = run(["fit", str(data), "--params", "K", "--out", str(tmp_path / "out")], capsys)
    assert rc == 2 and "pip install 'pbrlab[optimal]'" in err and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()


def made_up_result() -> FitResult:
    """A FitResult of made-up numbers (K identified, Phi not, the two on a ridge): the report only draws and
    writes what it is given, so its test needs no fit."""
    kg = np.linspace(100, 200, 9)
    return FitResult(
        model="takache", names=("K", "Phi"), values={"K": 150.0, "Phi": 8.1e-8},
        params=PlantParams(K=150.0, Phi=8.1e-8), sigma=0.0102, X0=(0.31,), objective=-123.456,
        starts=[(-123.456, {"K": 150.0, "Phi": 8.1e-8}), (-120.0, {"K": 90.0, "Phi": 1.2e-7})],
        se={"K": 12.5, "Phi": math.inf}, corr=np.array([[1.0, -0.97], [-0.97, 1.0]]),
        intervals={"K": (130.0, 175.0), "Phi": None}, identifiable={"K": True, "Phi": False},
        profiles={"K": (kg, -123.456 + ((kg - 150) / 20) ** 2),
                  "Phi": (np.geomspace(6e-8, 1e-7, 7), np.full(7, -123.0))},
        threshold=THRESHOLD, residuals=[np.sin(np.arange(41.0))], autocorrelation=[np.r_[1.0, 0.1 * np.ones(20)]],
        predicted=[0.3 + 0.1 * (1 - np.exp(-np.arange(41) / 15))], experiments=("run.csv",),
        bounds={"K": (60.0, 240.0), "Phi": (4e-8, 1e-7)})


def numbers(table: str) -> dict[str, list[str]]:
    """The printed table's rows by their first cell (columns split on runs of two spaces)."""
    import re

    rows = [re.split(r"\s{2,}", line.strip()) for line in table.splitlines()[2:]]
    return {r[0]: r[1:] for r in rows}


def same(cell: str, value: float | None) -> bool:
    """A printed cell (6 significant digits) is the JSON number (null: not finite, printed inf)."""
    return cell == "inf" if value is None else float(cell) == float(f"{value:.6g}")


def test_output_folder_of_a_fit(tmp_path, data):
    from pbrlab.fit.data import read_data
    from pbrlab.modelfile import read_model

    r = made_up_result()
    out = write_fit(tmp_path / "out", r, read_data([data]))
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == sorted(FILES)
    s = json.loads((out / "summary.json").read_text())
    printed = numbers(text_table(r))
    for row in s["summary"]:
        cells = printed[row["parameter"]]
        assert same(cells[0], row["value"]) and same(cells[2], row["se"])
        if row["interval"] is None:
            assert cells[3] == NOT_IDENTIFIABLE and not row["identifiable"] and cells[2] == "inf"
        else:
            assert cells[3] == f"[{row['interval'][0]:.6g}, {row['interval'][1]:.6g}]"
    assert same(printed["sigma"][0], s["sigma"]) and same(printed["objective"][0], s["objective"])
    mf = read_model(out / "model.toml")
    assert mf.params == r.params and mf.intervals == {"K": (130.0, 175.0)}  # Phi: no interval it does not have
    assert mf.fit["data"] == ["run.csv"] and mf.fit["not_identifiable"] == ["Phi"]
    page = (out / "fit.html").read_text()
    assert NOT_IDENTIFIABLE in page and "thin ridge" in page and "K and Phi (-0.970)" in page
    for png in ("fit.png", "profiles.png", "residuals.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_no_profiles_gives_no_interval_and_no_profile_figure(tmp_path, capsys):
    from pbrlab.fit.synthetic import simulated_experiment
    from pbrlab.modelfile import read_model

    e = simulated_experiment(np.full(40, 0.05), np.full(40, 600.0), 0.3, Ts=0.1, noise=0.01, seed=3)
    out = tmp_path / "out"
    rc, stdout, err = run(["fit", str(write_csv(tmp_path / "sim.csv", e)), "--params", "K", "--starts", "1",
                           "--no-profiles", "--out", str(out)], capsys)
    assert rc == 0, err
    assert NOT_PROFILED in stdout and NOT_IDENTIFIABLE not in stdout
    assert not [line for line in err.splitlines() if line.startswith("profile")]  # no profile was computed
    row = json.loads((out / "summary.json").read_text())["summary"][0]
    assert row["interval"] is None and not row["profiled"]
    assert not (out / "profiles.png").exists() and read_model(out / "model.toml").intervals == {}
    assert "profiles.png" not in (out / "fit.html").read_text()


def to_historian(path: Path, e: Experiment, *, bad: dict[int, float]) -> Path:
    """An experiment as the historian `pbrlab control` writes (through the live package's writer): one good tick
    per sample, D_applied and q0 of its interval; ``bad``: ticks whose y is this wild value with a Bad status."""
    from pbrlab.live.historian import Historian, TickRecord, utc_now

    D, q0 = np.append(e.D, e.D[-1]), np.append(e.q0, e.q0[-1])
    with Historian(path, meta={"controller": "pi", "Ts": repr(e.Ts)}) as h:
        for k in range(e.n + 1):
            wild = k in bad
            h.record(TickRecord(k=k, t=e.t0 + k * e.Ts, wall=utc_now(), y=bad.get(k, float(e.y[k])),
                                y_status=0x80000000 if wild else 0, q0=float(q0[k]), y_ref=0.4, y_ref_dot=0.0,
                                verdict="bad-status" if wild else "good", D_asked=float(D[k]),
                                D_applied=float(D[k]), D_written=float(D[k]), response="hold" if wild else "control"),
                     state=None)
    return path


@pytest.mark.slow
def test_a_real_fit_end_to_end(tmp_path, capsys):
    """Two experiments simulated from a plant off Table 1 (K x1.3, J_resp x1.2; 1 % noise), one read from a
    historian with Bad ticks of wild y (left out, or the fit would be far off), one from a CSV: every file is
    written, the printed numbers are summary.json's, and the truth lies inside each 95 % interval given."""
    from pbrlab.fit.synthetic import simulated_experiment
    from pbrlab.modelfile import read_model
    from pbrlab.models import TakacheModel

    base = PlantParams()
    truth = dataclasses.replace(base, K=1.3 * base.K, J_resp=1.2 * base.J_resp)
    n = 120  # 12 h at Ts = 0.1 h
    D = np.repeat([0.02, 0.06, 0.03, 0.08], n // 4)
    q0 = np.tile(np.repeat([250.0, 1000.0], n // 8), 4)
    exps = [simulated_experiment(D, q0, X0, plant=TakacheModel(truth), Ts=0.1, noise=0.01, seed=s, name=f"e{s}")
            for s, X0 in ((1, 0.3), (2, 0.6))]
    files = [to_historian(tmp_path / "run.sqlite", exps[0], bad={10: 9.0, 11: 0.001}),
             write_csv(tmp_path / "run.csv", exps[1])]
    out = tmp_path / "out"
    rc, stdout, err = run(["fit", *map(str, files), "--params", "K,J_resp", "--starts", "2", "--seed", "1",
                           "--out", str(out)], capsys)
    assert rc == 0, err
    assert "start 1/2" in err and "wrote" in err
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == sorted(FILES)
    s = json.loads((out / "summary.json").read_text())
    printed = numbers(stdout)
    for row in s["summary"]:
        cells = printed[row["parameter"]]
        assert same(cells[0], row["value"]) and same(cells[2], row["se"])
        if row["interval"] is not None:
            assert cells[3] == f"[{row['interval'][0]:.6g}, {row['interval'][1]:.6g}]"
            lo, hi = row["interval"]
            assert lo <= getattr(truth, row["parameter"]) <= hi, row
        else:
            assert cells[3] == NOT_IDENTIFIABLE
    assert same(printed["sigma"][0], s["sigma"]) and same(printed["objective"][0], s["objective"])
    mf = read_model(out / "model.toml")
    assert mf.params.K == s["summary"][0]["value"] and mf.fit["data"] == ["run.sqlite", "run.csv"]
    assert [d["samples"] for d in s["data"]] == [n + 1 - 2, n + 1]  # the two Bad ticks are no samples
