"""Model files read by the commands: simulate --plant/--model, serve-plant --plant, control --model, study economic
--model, the sweep's and the tune's spec keys plant/model and draws from a file's intervals, the MPC's model."""

from __future__ import annotations

import csv
import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

from pbrlab import get_scenario, simulate
from pbrlab.batch import simulate_batch
from pbrlab.cli import main
from pbrlab.control import LinearizingController, ModelFreeController, PIController
from pbrlab.modelfile import FORMAT, ModelFile, read_model, write_model
from pbrlab.models import PlantParams, SimplifiedModel, SimplifiedParams, TakacheModel
from pbrlab.sweep.spec import SpecError, engine_columns, load_spec, parse_spec
from pbrlab.tune import TuneSpecError, load_tune_spec, parse_tune_spec

K_FILE = 156.0  # K x 1.3 of Table 1's 120 µmol m^-2 s^-1 (the issue's verification plant)
PHI_INTERVAL = (1.0e-7, 1.24e-7)  # around Table 1's Phi' = 1.12e-7 mol µmol^-1


@pytest.fixture
def kfile(tmp_path) -> Path:
    """A plant whose K differs from Table 1, with an interval for Phi."""
    return write_model(tmp_path / "model-k156.toml",
                       ModelFile("takache", PlantParams(K=K_FILE), intervals={"Phi": PHI_INTERVAL}))


def _column(folder: Path, name: str) -> np.ndarray:
    with open(folder / "trajectory.csv", newline="") as fh:
        return np.array([float(r[name]) for r in csv.DictReader(fh)])


def _refusal(capsys, *words: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pbrlab: error: ") and all(w in err[0] for w in words), err
    return err[0]


# --- simulate ---------------------------------------------------------------------------------------------------


def test_simulate_plant_file_is_the_plant_of_the_run(tmp_path, kfile, capsys):
    assert main(["simulate", "light-step", "--plant", str(kfile), "--noise", "0", "--out", str(tmp_path / "a")]) == 0
    X = _column(tmp_path / "a", "X")
    sc = get_scenario("light-step")
    ref = simulate(sc, ModelFreeController(), plant=TakacheModel(K=K_FILE), noise=0.0)  # the API, same plant
    table1 = simulate(sc, ModelFreeController(), noise=0.0)
    np.testing.assert_array_equal(X, ref.X)  # the CSV holds repr(float): exact
    assert np.max(np.abs(X - table1.X)) > 1e-3  # K changed the run
    settings = json.loads((tmp_path / "a" / "metrics.json").read_text())["settings"]
    assert settings["plant"]["K"] == K_FILE
    assert settings["plant_file"] == {"path": str(kfile), "sha256": hashlib.sha256(kfile.read_bytes()).hexdigest(),
                                      "model": "takache", "changed": {"K": K_FILE}}


def test_simulate_model_file_is_the_laws_model(tmp_path, kfile, capsys):
    out = tmp_path / "b"
    assert main(["simulate", "light-step", "--controller", "model-based", "--model", str(kfile), "--noise", "0",
                 "--out", str(out)]) == 0
    D = _column(out, "D")
    sc = get_scenario("light-step")
    ref = simulate(sc, LinearizingController(TakacheModel(K=K_FILE)), noise=0.0)
    np.testing.assert_array_equal(D, ref.D)
    assert np.max(np.abs(D - simulate(sc, LinearizingController(TakacheModel()), noise=0.0).D)) > 1e-4
    settings = json.loads((out / "metrics.json").read_text())["settings"]
    assert settings["model_file"]["path"] == str(kfile) and "plant_file" not in settings
    assert settings["plant"]["K"] == PlantParams().K  # the plant stays Table 1


def test_a_simplified_model_file_gives_the_simplified_law(tmp_path, capsys):
    f = write_model(tmp_path / "s.toml", ModelFile("simplified", SimplifiedParams(mu0=0.07)))
    assert main(["simulate", "light-step", "--controller", "model-based", "--model", str(f), "--out",
                 str(tmp_path / "s")]) == 0
    D = _column(tmp_path / "s", "D")
    np.testing.assert_array_equal(D, simulate(get_scenario("light-step"),
                                              LinearizingController(SimplifiedModel(mu0=0.07))).D)


BAD_FILES = {
    "missing": None,
    "not TOML": "format = \n",
    "unknown key": f'format = "{FORMAT}"\nmodel = "takache"\n[params]\nKk = 1.0\n',
    "bad value": f'format = "{FORMAT}"\nmodel = "takache"\n[params]\nK = -5.0\n',
    "old format": 'format = "pbrlab-model/0"\nmodel = "takache"\n',
}
WORDS = {"missing": "cannot read", "not TOML": "invalid TOML", "unknown key": "Kk", "bad value": "params.K",
         "old format": "pbrlab-model/1"}


def _bad(tmp_path: Path, case: str) -> Path:
    f = tmp_path / f"bad-{case.replace(' ', '-')}.toml"
    if BAD_FILES[case] is not None:
        f.write_text(BAD_FILES[case])
    return f


@pytest.mark.parametrize("case", list(BAD_FILES))
@pytest.mark.parametrize("flag", ["--plant", "--model"])
def test_simulate_refuses_a_bad_file_in_one_line_and_writes_nothing(tmp_path, capsys, case, flag):
    f, out = _bad(tmp_path, case), tmp_path / "out"
    before = sorted(tmp_path.iterdir())
    extra = ["--controller", "model-based"] if flag == "--model" else []
    assert main(["simulate", "light-step", *extra, flag, str(f), "--out", str(out)]) == 2
    _refusal(capsys, f"{flag}: {f}", WORDS[case])
    assert sorted(tmp_path.iterdir()) == before


@pytest.mark.parametrize("argv,words", [
    (["--controller", "model-free"], ["--model applies to the model-based controller only"]),
    (["--controller", "model-based", "--mu0", "0.1"], ["give --mu0 or --model, not both"]),
])
def test_model_flag_mismatches(tmp_path, kfile, capsys, argv, words):
    assert main(["simulate", "light-step", *argv, "--model", str(kfile), "--out", str(tmp_path / "o")]) == 2
    _refusal(capsys, *words)
    assert not (tmp_path / "o").exists()


# --- serve-plant, control, study economic: the file reaches the command; a bad one is refused first ---------------


def test_serve_plant_serves_the_files_plant(monkeypatch, kfile, capsys):
    pytest.importorskip("asyncua")
    import pbrlab.live.server as server

    seen = {}

    async def fake_serve(cfg, announce=print, *, plant=None):  # what the command hands the reactor
        seen["plant"] = plant
        return 0.0

    monkeypatch.setattr(server, "serve", fake_serve)
    assert main(["serve-plant", "--lockstep", "--plant", str(kfile)]) == 0
    assert isinstance(seen["plant"], TakacheModel) and seen["plant"].params == PlantParams(K=K_FILE)
    assert main(["serve-plant", "--lockstep"]) == 0 and seen["plant"] is None  # Table 1 by default


@pytest.mark.parametrize("case", ["missing", "unknown key"])
def test_live_commands_refuse_a_bad_file_before_any_connection(tmp_path, capsys, case):
    pytest.importorskip("asyncua")
    f = _bad(tmp_path, case)
    port = "opc.tcp://127.0.0.1:9"  # never dialled: the file is refused first
    assert main(["serve-plant", "--endpoint", port, "--lockstep", "--plant", str(f)]) == 2
    _refusal(capsys, f"--plant: {f}", WORDS[case])
    db = tmp_path / "run.sqlite"
    assert main(["control", "--endpoint", port, "--controller", "model-based", "--model", str(f), "--db",
                 str(db)]) == 2
    _refusal(capsys, f"--model: {f}", WORDS[case])
    assert not list(tmp_path.glob("run.sqlite*"))


def test_study_economic_refuses_a_bad_model_file_before_any_work(tmp_path, capsys):
    f, out = _bad(tmp_path, "bad value"), tmp_path / "econ"
    assert main(["study", "economic", "--model", str(f), "--out", str(out)]) == 2
    _refusal(capsys, f"--model: {f}", "params.K")
    assert not out.exists()


def test_the_mpc_study_runs_the_files_model(tmp_path):
    pytest.importorskip("casadi")
    from pbrlab.study.economic import FILE_LABEL, MPCSettings, model_labels, mpc_run

    f = write_model(tmp_path / "s.toml", ModelFile("simplified", SimplifiedParams(mu0=0.07)))
    s = MPCSettings(seeds=1, horizon=1.0, duration=1.0, model_file=str(f))
    assert model_labels(s)[-1] == FILE_LABEL and FILE_LABEL not in model_labels(MPCSettings())
    by_file, by_label = mpc_run(FILE_LABEL, 0, s), mpc_run("simplified mu0=0.07", 0, s)
    assert by_file["net"] == by_label["net"] and by_file["solves"] == by_label["solves"] > 0


def test_economic_mpc_takes_a_model_files_model(kfile):
    pytest.importorskip("casadi")
    from pbrlab.optimal.mpc import EconomicMPC

    mpc = EconomicMPC(get_scenario("daylight"), model=read_model(kfile).growth_model(), horizon=1.0)
    np.testing.assert_array_equal(mpc.P_model, TakacheModel(K=K_FILE).packed)
    from pbrlab.optimal import make_problem

    problem = make_problem(get_scenario("daylight"), plant=read_model(kfile).growth_model())
    np.testing.assert_array_equal(problem.P, TakacheModel(K=K_FILE).packed)


# --- the sweep's and the tune's spec keys -------------------------------------------------------------------------

SWEEP = """[sweep]
scenario = "light-step"
seeds = 2
{plant}
[random]
samples = 4
"plant.Phi" = {{ uniform = {phi} }}
[[controller]]
kind = "pi"
"""


def _sweep(folder: Path, plant: str = 'plant = "model-k156.toml"', phi: str = '"interval"') -> Path:
    spec = folder / "spec.toml"
    spec.write_text(SWEEP.format(plant=plant, phi=phi))
    return spec


def test_sweep_nominal_plant_and_draws_within_the_files_interval(tmp_path, kfile, monkeypatch):
    monkeypatch.chdir(os.path.dirname(tmp_path))  # the file is found beside the spec, not in the cwd
    spec = load_spec(_sweep(tmp_path))
    rows = spec.rows(0, spec.n_runs)
    assert np.all(rows["plant.K"] == K_FILE) and spec.axes == ["plant.Phi"]
    lo, hi = PHI_INTERVAL
    assert np.all((rows["plant.Phi"] >= lo) & (rows["plant.Phi"] <= hi)) and np.unique(rows["plant.Phi"]).size == 4
    assert spec.to_dict()["random"]["plant.Phi"] == {"uniform": [lo, hi]}
    assert parse_spec(spec.to_dict()) == spec  # the canonical form stands alone (a worker reads no file)
    inline = load_spec(_sweep(tmp_path, plant=f"plant = {{ K = {K_FILE} }}", phi=f"[{lo!r}, {hi!r}]"))
    assert inline.digest == spec.digest  # a file and its fields in the spec are one sweep
    # the engine runs that plant: the run of simulate with the same plant, controller and seed
    res = simulate_batch(engine_columns(spec.rows(0, 1)), "light-step", record=True)
    tr = simulate(get_scenario("light-step"), PIController(),
                  plant=TakacheModel(K=K_FILE, Phi=float(rows["plant.Phi"][0])), seed=int(rows["seed"][0]))
    np.testing.assert_allclose(res.X[0], tr.X, rtol=1e-9, atol=0)  # the engine's tolerance (tests/batch)
    assert res.run_settings(0).plant["K"] == K_FILE


@pytest.mark.parametrize("plant,phi,words", [
    ('plant = "nowhere.toml"', '"interval"', ["[sweep] plant", "nowhere.toml", "cannot read"]),
    ('model = "model-k156.toml"', "[1.0e-7, 1.2e-7]", ["[sweep] model", "holds a 'takache' model",
                                                          "takes a 'simplified'"]),
    ("", '"interval"', ["[random] \"plant.Phi\"", "no plant model file is given"]),
    ('plant = { Kk = 1.0 }', "[1.0e-7, 1.2e-7]", ['[sweep] plant', "unknown key 'Kk'"]),
    ('plant = 3', "[1.0e-7, 1.2e-7]", ["[sweep] plant", "must be the path of a 'takache' model file"]),
])
def test_sweep_refusals(tmp_path, kfile, plant, phi, words):
    with pytest.raises(SpecError) as e:
        load_spec(_sweep(tmp_path, plant, phi))
    assert "\n" not in str(e.value) and all(w in str(e.value) for w in words), str(e.value)


def test_sweep_draw_of_a_field_without_interval(tmp_path, kfile):
    (tmp_path / "spec.toml").write_text(SWEEP.format(plant='plant = "model-k156.toml"', phi='"interval"')
                                        .replace('"plant.Phi"', '"plant.K"'))
    with pytest.raises(SpecError, match=r"has no interval for K \(intervals: Phi\)"):
        load_spec(tmp_path / "spec.toml")


def test_sweep_command_refuses_a_bad_plant_in_one_line(tmp_path, capsys):
    spec, out = _sweep(tmp_path, 'plant = "nowhere.toml"'), tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out)]) == 2
    _refusal(capsys, "[sweep] plant", "nowhere.toml")
    assert not out.exists()


TUNE = """[tune]
scenario = "light-step"
seeds = 1
generations = 1
popsize = 2
{nominal}
[draws]
samples = 3
"plant.Phi" = {{ loguniform = {phi} }}
[[design]]
kind = "{kind}"
[design.search]
{search}
"""


def _tune(folder: Path, nominal: str = 'plant = "model-k156.toml"', kind: str = "pi",
          search: str = "tau_c = [0.3, 4.0]", phi: str = '"interval"') -> Path:
    (folder / "tune.toml").write_text(TUNE.format(nominal=nominal, kind=kind, search=search, phi=phi))
    return folder / "tune.toml"


def test_tune_nominal_plant_and_draws(tmp_path, kfile):
    spec = load_tune_spec(_tune(tmp_path))
    for validation in (False, True):
        d = spec.plant_draws(validation)
        n = spec.validation_samples if validation else spec.samples
        assert d["plant.K"].tolist() == [K_FILE] * n
        assert np.all((d["plant.Phi"] >= PHI_INTERVAL[0]) & (d["plant.Phi"] <= PHI_INTERVAL[1]))
    assert spec.to_dict()["tune"]["plant"] == dict(vars(PlantParams(K=K_FILE)))
    assert parse_tune_spec(spec.to_dict()) == spec
    from pbrlab.tune.objective import RunSet

    assert set(RunSet(spec).table()["plant.K"]) == {K_FILE}


def test_tune_model_file_fixes_the_controllers_model(tmp_path):
    write_model(tmp_path / "s.toml", ModelFile("simplified", SimplifiedParams(mu0=0.2)))
    spec = load_tune_spec(_tune(tmp_path, nominal='model = "s.toml"\nplant = { K = 130.0 }', kind="model-based",
                                search="lam = [0.5, 2.0]", phi="[1.0e-7, 1.2e-7]"))
    assert set(spec.plant_draws()["model.mu0"]) == {0.2} and set(spec.plant_draws()["plant.K"]) == {130.0}
    with pytest.raises(TuneSpecError, match=r"\[tune\] model fixes the controller's model"):
        load_tune_spec(_tune(tmp_path, nominal='model = "s.toml"', kind="model-based",
                             search='"model.mu0" = [0.1, 0.3]', phi="[1.0e-7, 1.2e-7]"))
