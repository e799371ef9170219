"""`pbrlab simulate` and `pbrlab reproduce` from the command line."""

import csv
import json

import pytest

from pbrlab.cli import main


def test_simulate_writes_trajectory_and_metrics(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "light-step", "--controller", "model-based", "--mu0", "0.07",
                 "--out", str(out), "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    rows = list(csv.reader(open(out / "trajectory.csv")))
    assert rows[0][:6] == ["t", "q0", "X", "y", "y_ref", "D"]
    assert len(rows) == 502 and float(rows[-1][0]) == 50.0
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["metrics"]["IAE"] == metrics["IAE"]
    assert saved["units"]["D"] == "h^-1" and saved["settings"]["controller"]["model.mu0"] == 0.07
    assert metrics["phases"][0]["offset_pct"] > 1.0  # mu0 too low: X above the reference
    assert not list(tmp_path.glob(".*partial*"))


def test_simulate_model_free_has_F_est(tmp_path, capsys):
    out = tmp_path / "mf"
    assert main(["simulate", "daylight", "--noise", "0", "--seed", "3", "--out", str(out)]) == 0
    header = open(out / "trajectory.csv").readline().strip().split(",")
    assert header[-1] == "F_est"
    assert "offset" in capsys.readouterr().out


@pytest.mark.parametrize("argv,needle", [
    (["simulate", "nowhere"], "nowhere"),
    (["simulate", "light-step", "--controller", "mpc"], "mpc"),
    (["simulate", "light-step", "--noise", "-0.1"], "-0.1"),
    (["simulate", "light-step", "--noise", "nan"], "nan"),
    (["simulate", "light-step", "--Ts", "0"], "Ts"),
    (["simulate", "light-step", "--Ts", "-1"], "Ts"),
    (["simulate", "light-step", "--tau", "0.1"], "tau"),
    (["simulate", "light-step", "--D-min", "0.4", "--D-max", "0.2"], "reversed"),
    (["simulate", "light-step", "--D-max", "inf"], "D_max"),
    (["simulate", "light-step", "--controller", "model-based", "--mu0", "-1"], "mu0"),
    (["simulate", "light-step", "--controller", "model-based", "--lambda", "0"], "lambda"),
    (["simulate", "light-step", "--mu0", "0.1"], "model-based"),
    (["simulate", "light-step", "--Kp", "abc"], "abc"),
    (["simulate", "light-step", "--seed", "-3"], "seed"),
    (["simulate", "light-step", "--noise", "1"], "[0, 1)"),  # the sweeps' rule (pbrlab.registry.check_noise)
    (["simulate", "light-step", "--seed", str(10**40)], "2**63 - 1"),
    (["simulate", "light-step", "--seed", str(2**63)], "2**63 - 1"),
    (["simulate", "light-step", "--controller", "pi", "--a", "-0.3"], "--a applies to the model-free"),
    (["simulate", "light-step", "--controller", "model-based", "--tau-c", "2"], "--tau-c applies to the pi"),
    (["simulate", "light-step", "--controller", "pi", "--lambda", "2"], "--lambda applies to the model-based"),
])
def test_simulate_bad_input_one_line_exit_2_nothing_written(argv, needle, tmp_path, capsys):
    out = tmp_path / "o"
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and err.startswith("pbrlab: error:") and needle in err
    assert list(tmp_path.iterdir()) == []


def test_every_tuning_of_the_registry_has_its_flag_unit_and_default(capsys):
    from pbrlab.registry import TUNINGS

    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for t in TUNINGS.values():
        assert f"{t.flag} " in text and f"[{t.unit}] (default {t.default:g})" in text
    assert "[kg m^-3] (default -0.2)" in text  # the iP's a is in kg m^-3


def _no_simulation(monkeypatch):
    """Make the command fail loudly if it simulates (the module, not pbrlab.simulate the function)."""
    import importlib

    def refuse(*args, **kwargs):
        raise AssertionError("simulated before the output folder was checked")

    monkeypatch.setattr(importlib.import_module("pbrlab.simulate"), "simulate", refuse)


@pytest.mark.parametrize("out", [".", ".."])
def test_out_of_the_current_folder_is_refused_before_any_work(out, tmp_path, monkeypatch, capsys):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    _no_simulation(monkeypatch)
    assert main(["simulate", "light-step", "--out", out]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pbrlab: error: --out") and "current folder" in err and len(err.splitlines()) == 1
    assert list(tmp_path.iterdir()) == [work] and list(work.iterdir()) == []


def test_default_out_is_checked_before_any_work(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "light-step_pi").mkdir()
    (tmp_path / "light-step_pi" / "notes.txt").write_text("mine")
    _no_simulation(monkeypatch)
    assert main(["simulate", "light-step", "--controller", "pi"]) == 2
    assert "'light-step_pi' is not empty and is not a pbrlab output" in capsys.readouterr().err
    assert [p.name for p in (tmp_path / "light-step_pi").iterdir()] == ["notes.txt"]


def test_default_out_is_written(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "light-step", "--controller", "pi", "--seed", str(2**63 - 1)]) == 0
    assert sorted(p.name for p in (tmp_path / "light-step_pi").iterdir()) == [".pbrlab", "metrics.json",
                                                                              "trajectory.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["light-step_pi"]


def test_refuses_a_foreign_nonempty_directory(tmp_path, capsys):
    (tmp_path / "keep.txt").write_text("mine")
    assert main(["simulate", "light-step", "--out", str(tmp_path)]) == 2
    assert "not a pbrlab output" in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]


def test_rerun_replaces_an_earlier_output(tmp_path):
    out = tmp_path / "r"
    assert main(["simulate", "light-step", "--out", str(out)]) == 0
    assert main(["simulate", "light-step", "--controller", "pi", "--out", str(out)]) == 0
    assert json.loads((out / "metrics.json").read_text())["settings"]["controller"]["kind"] == "pi"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


def test_reproduce_end_to_end(tmp_path, capsys):
    out = tmp_path / "results"
    assert main(["reproduce", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "[1/3] light-step" in captured.err  # progress
    for name in ("report.md", "report.html", "setpoints.csv", "study.json",
                 "figures/fig1_setpoints.png", "figures/fig2_block_diagram.png", "figures/fig3_light_step.png",
                 "figures/fig4_light.png", "figures/fig5_daylight.png",
                 "runs/light-step/model-free/trajectory.csv", "runs/daylight/pi/metrics.json",
                 "runs/light-step/model-based-mu0-0.07/trajectory.csv"):
        assert (out / name).is_file(), name
    study = json.loads((out / "study.json").read_text())
    verdicts = [c["verdict"] for c in study["claims"]]
    assert len(verdicts) == 5 and set(verdicts) <= {"holds", "does not hold"}
    # the two claims the controller tests establish independently (offset-free iP; mu0-sensitive law)
    assert verdicts[0] == "holds" and verdicts[1] == "holds"
    report = (out / "report.md").read_text()
    assert "Sign of a" in report and "a = -0.2" in report and "| claim |" in report
    # the erratum run with the printed a = +0.2 washes out
    assert study["metrics"]["light-step"]["model-free-a+0.2"]["washout"] is True
    assert (out / "report.html").read_text().startswith("<!DOCTYPE html>")
    # past the paper: the robustness sweep's store and the followed-setpoint study
    from pbrlab.sweep.store import load_results

    table = load_results(out / "sweeps" / "robustness")
    assert table.num_rows == 3 * 21 * 11 * 100
    assert sorted(set(table.column("label").to_pylist())) == ["model-based", "model-free", "pi"]
    assert "Past the paper: where each design" in report and "following X*(q0(t))" in report
    assert "`pbrlab study calibration --out results/calibration`" in report  # the loop closed on data (issue 17)
    for rel in ("figures/fig8_followed_setpoint.png", "sweeps/robustness/figures/success_model_mu0_noise.png",
                "sweeps/robustness/summary.md"):
        assert (out / rel).is_file(), rel


@pytest.mark.parametrize("argv", [
    ["simulate", "light-step", "--controller", "model-based", "--mu0", "-1"],
    ["simulate", "light-step", "--controller", "model-based", "--mu0", "nan"],
    ["control", "--controller", "model-based", "--mu0", "-1"],  # refused before any connection
])
def test_a_bad_mu0_names_the_flag_typed_not_the_dataclass_field(argv, tmp_path, monkeypatch, capsys):
    """Issue 16, item 10: the message names --mu0, as the user typed it, not SimplifiedParams.mu0."""
    monkeypatch.chdir(tmp_path)
    _no_simulation(monkeypatch)
    assert main([*argv, *(["--out", str(tmp_path / "o")] if argv[0] == "simulate" else ["--db", "r.sqlite"])]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pbrlab: error: --mu0 must be") and len(err.strip().splitlines()) == 1, err
    assert "SimplifiedParams" not in err and argv[-1] in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", ["simulate", "control"])
def test_the_help_shows_the_default_controller(command, capsys):
    """Issue 16, item 10: `pbrlab simulate` without --controller runs the default kind; the help says which."""
    from pbrlab.cli import build_parser

    default = next(a.default for a in build_parser()._subparsers._group_actions[0].choices[command]._actions
                   if a.dest == "controller")
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"(default {default})" in text.split("--controller {")[-1].split("--mu0 MU0")[0]  # its own help


@pytest.mark.parametrize("command", ["simulate", "reproduce"])
@pytest.mark.parametrize("where", ["loop", "loop/inner", "a"])
def test_out_through_a_symlink_loop_is_one_line_exit_2(command, where, tmp_path, monkeypatch, capsys):
    """Issue 16, item 13: `--out` that is (or goes through) a symlink loop: one line, exit 2, nothing written."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "loop").symlink_to("loop")
    (tmp_path / "a").symlink_to("b")
    (tmp_path / "b").symlink_to("a")
    _no_simulation(monkeypatch)
    argv = [command, *(["light-step"] if command == "simulate" else []), "--out", where]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("pbrlab: error:") and len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err and sorted(p.name for p in tmp_path.iterdir()) == ["a", "b", "loop"]
