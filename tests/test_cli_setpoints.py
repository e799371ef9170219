"""`pbrlab setpoints`: output formats and one-line errors with exit status 2."""

import json

import pytest

from pbrlab import TakacheModel, optimal_setpoint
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
    assert not list(tmp_path.glob(".*part"))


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
