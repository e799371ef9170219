"""`pbrlab setpoints`: output formats and one-line errors with exit status 2."""

import json

import pytest

from pbrlab import SimplifiedModel, TakacheModel, optimal_setpoint
from pbrlab.cli import main


def test_json_matches_library(capsys):
    assert main(["setpoints", "--q0", "100,600", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    sp = optimal_setpoint(TakacheModel(), [100.0, 600.0])
    assert [r["X"] for r in rows] == pytest.approx(list(sp.X), rel=1e-15)


def test_range_is_inclusive_and_csv(capsys):
    assert main(["setpoints", "--range", "100:1000:50", "--csv", "--model", "simplified"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0] == "q0,X,D,P"
    assert len(lines) == 1 + 19 and lines[-1].startswith("1000.0,")


def test_plot_writes_png(tmp_path, capsys):
    out = tmp_path / "fig1.png"
    assert main(["setpoints", "--q0", "100", "--plot", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # nothing else in the folder: no temporary file (pbrlab.io.TMP_PREFIX) and no write probe left behind
    assert [p.name for p in tmp_path.iterdir()] == ["fig1.png"]


@pytest.mark.parametrize("argv,needle", [
    (["setpoints", "--q0", "100,abc"], "'abc'"),
    (["setpoints", "--q0", "-5"], "-5"),
    (["setpoints", "--q0", "nan"], "nan"),
    (["setpoints", "--range", "100:50:10"], "100:50:10"),
    (["setpoints", "--range", "1:2"], "START:STOP:STEP"),
    (["setpoints", "--model", "lab"], "lab"),
    (["setpoints", "--q0", "1", "--range", "1:2:1"], "not allowed"),
    (["setpoints", "--plot", "fig.txt"], "fig.txt"),
    (["setpoints", "--plot", "/nonexistent-dir/f.png"], "does not exist"),
    (["frobnicate"], "frobnicate"),
])
def test_bad_arguments_one_line_exit_2(argv, needle, capsys, tmp_path):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert err.startswith("pbrlab: error:") and needle in err


@pytest.mark.parametrize("model", ["plant", "simplified"])
@pytest.mark.parametrize("q0", ["0", "1e-320", "1e6"])
def test_every_q0_of_the_domain_gives_a_row(model, q0, capsys):
    assert main(["setpoints", "--model", model, "--q0", q0, "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["rows"]
    m = TakacheModel() if model == "plant" else SimplifiedModel()
    sp = optimal_setpoint(m, float(q0))
    assert [row["X"], row["D"], row["P"]] == [float(sp.X), float(sp.D), float(sp.P)]
    if float(q0) < 1.0:  # darkness: no culture can be kept
        assert row["X"] == row["D"] == row["P"] == 0.0
    else:
        assert row["X"] > 0 and 0 < row["D"] <= 0.5


def test_range_from_darkness(capsys):
    assert main(["setpoints", "--model", "simplified", "--range", "0:1000:100", "--csv"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 12 and lines[1] == "0.0,0.0,0.0,0.0"


def test_light_above_the_domain_is_refused(capsys):
    assert main(["setpoints", "--model", "simplified", "--q0", "600,1e7"]) == 2
    err = capsys.readouterr().err
    assert err == "pbrlab: error: q0 must be finite and in [0, 1e+06] µmol m^-2 s^-1, got 10000000.0\n"
