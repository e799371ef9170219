"""``pbrlab serve-plant --plant FILE`` and ``pbrlab control --model FILE`` as a user runs them (subprocesses over
loopback, lockstep): the live run is simulate's run of that plant under that law's model, and the historian records
the file."""

from __future__ import annotations

import hashlib

import numpy as np

from pbrlab import get_scenario, simulate
from pbrlab.control import LinearizingController
from pbrlab.live.historian import RunLog
from pbrlab.modelfile import ModelFile, write_model
from pbrlab.models import PlantParams, TakacheModel

from .test_cli_live import pbrlab, serve_plant

K_FILE = 156.0  # K x 1.3 of Table 1's 120 µmol m^-2 s^-1
TICKS = 40


def test_the_files_plant_served_and_the_files_model_controlling(tmp_path):
    f = write_model(tmp_path / "k.toml", ModelFile("takache", PlantParams(K=K_FILE)))
    db = tmp_path / "run.sqlite"
    with serve_plant("--lockstep", "--plant", str(f), log=tmp_path / "server.log") as ep:
        p = pbrlab("control", "--endpoint", ep, "--controller", "model-based", "--model", str(f), "--db", str(db),
                   "--ticks", str(TICKS))
    assert p.returncode == 0, p.stderr
    with RunLog(db) as log:
        rows, meta = log.ticks(), log.meta
    sc = get_scenario("light-step")  # serve-plant's default scenario, seed 0 and 1 % noise: simulate's defaults
    off = simulate(sc, LinearizingController(TakacheModel(K=K_FILE)), plant=TakacheModel(K=K_FILE))
    table1 = simulate(sc, LinearizingController(TakacheModel(K=K_FILE)))
    y, D = (np.array([getattr(r, name) for r in rows]) for name in ("y", "D_written"))
    assert len(rows) == TICKS
    np.testing.assert_allclose(y, off.y[:TICKS], rtol=0, atol=1e-9)  # the lockstep tolerance of test_end_to_end
    np.testing.assert_allclose(D, off.D[:TICKS], rtol=0, atol=1e-9)
    assert np.max(np.abs(y - table1.y[:TICKS])) > 1e-4  # the served plant is not Table 1's
    assert meta["model_file"] == {"path": str(f), "sha256": hashlib.sha256(f.read_bytes()).hexdigest(),
                                  "model": "takache", "changed": {"K": K_FILE}}
