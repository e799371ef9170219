"""The batch engine against the single-run simulator, solve_ivp and its own invariances."""

import numpy as np
import pytest

from pbrlab import TakacheModel
from pbrlab.batch import METRICS, simulate_batch
from pbrlab.control import Bounds, LinearizingController, ModelFreeController, PIController
from pbrlab.metrics import run_metrics
from pbrlab.models import SimplifiedModel
from pbrlab.scenarios import get_scenario
from pbrlab.simulate import simulate_many
from tests.replay import replay_solve_ivp

# Runs that differ in every kind of column the engine takes, and the same runs as controller objects.
RUNS = {
    "controller": ["model-free", "model-based", "pi", "model-free", "model-based", "pi", "model-free"],
    "seed": [0, 1, 2, 3, 4, 5, 6],
    "lam": [1.0, 1.0, 1.0, 1.0, 2.5, 1.0, 1.0],
    "a": [-0.2, -0.2, -0.2, -0.4, -0.2, -0.2, 0.2],
    "Kp": [5.0, 5.0, 5.0, 2.0, 5.0, 5.0, 5.0],
    "tau": [1.5, 1.5, 1.5, 0.8, 1.5, 1.5, 1.5],
    "tau_c": [1.0, 1.0, 2.0, 1.0, 1.0, 0.5, 1.0],
    "quadrature": ["simpson", "simpson", "simpson", "trapezoid", "simpson", "simpson", "simpson"],
    "model.mu0": [0.14, 0.07, 0.14, 0.14, 0.21, 0.14, 0.14],
    "plant.K": [120.0, 120.0, 150.0, 100.0, 120.0, 120.0, 120.0],
    "X0": [0.17, 0.17, 0.17, 0.3, 0.17, 0.05, 0.17],
}


def _single_runs(sc, noise, Ts=0.1):
    trs = []
    for i, kind in enumerate(RUNS["controller"]):
        if kind == "model-based":
            c = LinearizingController(SimplifiedModel(mu0=RUNS["model.mu0"][i]), lam=RUNS["lam"][i])
        elif kind == "model-free":
            c = ModelFreeController(a=RUNS["a"][i], Kp=RUNS["Kp"][i], tau=RUNS["tau"][i], Ts=Ts,
                                    quadrature=RUNS["quadrature"][i])
        else:
            c = PIController(tau_c=RUNS["tau_c"][i], Ts=Ts)
        run_sc = type(sc)(sc.name, sc.version, sc.light, sc.reference, RUNS["X0"][i], sc.duration)
        trs.append(simulate_many(run_sc, [c], plant=TakacheModel(K=RUNS["plant.K"][i]), noise=noise,
                                 seed=RUNS["seed"][i], Ts=Ts)[0])
    return trs


@pytest.mark.parametrize("name", ["light-step", "daylight", "daylight-followed"])
@pytest.mark.parametrize("noise", [0.0, 0.02])
def test_batch_equals_single_runs(name, noise):
    # Without noise X agrees to 1e-9 relative; with noise, run i draws the stream of seed i,
    # so the noisy trajectories agree just as closely.
    sc = get_scenario(name)
    res = simulate_batch({**RUNS, "noise": [noise] * 7}, sc, record=True)
    singles = _single_runs(sc, noise)
    for i, tr in enumerate(singles):
        np.testing.assert_allclose(res.X[i], tr.X, rtol=1e-9, atol=0)
        np.testing.assert_allclose(res.y[i], tr.y, rtol=1e-9, atol=0)
        np.testing.assert_allclose(res.D[i], tr.D, rtol=0, atol=1e-9)
        if "F_est" in tr.extras:
            np.testing.assert_allclose(res.F_est[i], tr.F_est, rtol=1e-7, atol=1e-12)
    assert res.metrics["washout"][6]  # the printed a = +0.2 washes out, in both paths
    assert np.min(singles[6].X) < 0.01


@pytest.mark.parametrize("name", ["light-step", "daylight", "daylight-followed"])
def test_batch_metrics_equal_run_metrics(name):
    sc = get_scenario(name)
    res = simulate_batch({**RUNS, "noise": [0.01] * 7}, sc)
    for i, tr in enumerate(_single_runs(sc, 0.01)):
        m = run_metrics(tr, sc.phases())
        last = m.phases[-1]
        want = {"IAE": m.IAE, "ISE": m.ISE, "total_variation_D": m.total_variation_D,
                "time_at_bound": m.time_at_bound, "harvested": m.harvested, "productivity": m.productivity,
                "batch_time": m.batch_time, "offset": last.offset, "offset_pct": last.offset_pct,
                "reach_time": last.reach_time, "settling_time": last.settling_time,
                "X_min": tr.X.min(), "X_final": tr.X[-1]}
        for k, v in want.items():
            np.testing.assert_allclose(res.metrics[k][i], v, rtol=1e-8, atol=1e-12, err_msg=f"run {i} {k}")
        assert res.metrics["washout"][i] == m.washout
    assert set(res.metrics) == set(METRICS)


@pytest.mark.parametrize("name,Ts", [("light-step", 0.1), ("daylight", 0.1), ("daylight", 0.5)])
def test_batch_plant_matches_solve_ivp(name, Ts):
    # Replay the recorded ZOH D of a noisy model-free run with DOP853 at rtol 1e-11.
    sc = get_scenario(name)
    res = simulate_batch({"controller": ["model-free"], "tau": [1.5 if Ts == 0.1 else 2 * Ts], "seed": [4]},
                         sc, Ts, record=True)
    X = replay_solve_ivp(sc, res.t, res.D[0])
    np.testing.assert_allclose(res.X[0], X, rtol=1e-8, atol=0)


def test_a_run_does_not_depend_on_its_neighbours_or_the_chunking():
    rng = np.random.default_rng(3)
    N = 40
    runs = {"controller": rng.choice(["model-free", "model-based", "pi"], N), "seed": rng.integers(0, 1000, N),
            "noise": rng.uniform(0, 0.05, N), "model.mu0": rng.uniform(0.05, 0.25, N)}
    a = simulate_batch(runs)
    perm = rng.permutation(N)
    b = simulate_batch({k: np.asarray(v)[perm] for k, v in runs.items()}, chunk=7)
    for k in METRICS:
        np.testing.assert_array_equal(a.metrics[k][perm], b.metrics[k])
    c = simulate_batch(runs)  # determinism: same input, identical arrays
    for k in METRICS:
        np.testing.assert_array_equal(a.metrics[k], c.metrics[k])


def test_a_table_packed_block_by_block_gives_the_same_runs(monkeypatch):
    # simulate_batch packs a large table in blocks of PACK_BLOCK runs (memory); with blocks of 8 runs and kernel
    # chunks of 3, every figure, trajectory and filled-in column is what one block gives
    from pbrlab.batch import engine

    rng = np.random.default_rng(5)
    N = 21
    runs = {"controller": rng.choice(["model-free", "model-based", "pi"], N), "seed": rng.integers(0, 1000, N),
            "plant.Phi": rng.choice([0.9e-7, 1.0e-7], N), "tau": np.full(N, 1.0)}
    a = simulate_batch(runs, record=True)
    monkeypatch.setattr(engine, "PACK_BLOCK", 8)
    b = simulate_batch(runs, record=True, chunk=3)
    for k in METRICS:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k])
    for name in ("X", "y", "D", "F_est"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.columns.keys() == b.columns.keys()
    for k in a.columns:
        np.testing.assert_array_equal(a.columns[k], b.columns[k])
    assert b.settings(17) == a.settings(17)  # a run of the third block says what produced it


def test_bounds_and_no_trajectories_unless_asked():
    res = simulate_batch({"controller": ["pi", "model-based"]}, D_max=0.2, record=True)
    assert res.D.max() <= 0.2 and res.D.min() >= 0.0
    tr = simulate_many(get_scenario("light-step"), [PIController(bounds=Bounds(0, 0.2))], bounds=Bounds(0, 0.2),
                       seed=0)[0]
    np.testing.assert_allclose(res.X[0], tr.X, rtol=1e-9)
    assert simulate_batch({"controller": ["pi"]}).X is None
    assert simulate_batch({"controller": np.array([], dtype=str)}).N == 0


@pytest.mark.parametrize("runs,match", [
    ({"controller": ["mpc"]}, "'controller': 'mpc'"),
    ({"controller": ["pi"], "gain": [1.0]}, "unknown run column 'gain'"),
    ({"controller": ["pi"], "noise": [-0.1]}, "'noise': -0.1"),
    ({"controller": ["pi", "pi"], "noise": [0.1]}, "one entry per run"),
    ({"controller": ["model-free"], "tau": [0.25]}, "tau must be a whole number"),
    ({"controller": ["model-free"], "a": [0.0]}, "'a'"),
    ({"controller": ["pi"], "seed": [1.5]}, "'seed' must hold integers"),
    ({"controller": ["pi"], "plant.K": [-1.0]}, "PlantParams.K"),
    ({"controller": ["pi"], "model.alpha_hat": [2.0]}, "SimplifiedParams.alpha_hat"),
    ({"controller": ["pi"], "X0": [0.0]}, "'X0'"),
    ({"noise": [0.1]}, "'controller' column"),
])
def test_bad_run_tables_are_one_clear_line(runs, match):
    with pytest.raises(ValueError, match=match) as exc:
        simulate_batch(runs)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("runs,column", [
    ({"controller": ["pi"], "tau_c": [True]}, "tau_c"),       # before: read as 1.0
    ({"controller": ["pi"], "X0": [True]}, "X0"),
    ({"controller": ["pi"], "X0": ["0.2"]}, "X0"),             # before: read as 0.2
    ({"controller": ["pi"], "noise": [False]}, "noise"),
    ({"controller": ["pi"], "plant.K": ["130"]}, "plant.K"),
    ({"controller": ["model-based"], "model.mu0": [True]}, "model.mu0"),
])
def test_bools_and_strings_in_float_columns_are_a_type_error(runs, column):
    with pytest.raises(TypeError, match=f"run column '{column}' must hold numbers") as exc:
        simulate_batch(runs)
    assert "\n" not in str(exc.value)


def test_bad_batch_settings():
    with pytest.raises(ValueError, match="whole number of Ts"):
        simulate_batch({"controller": ["pi"]}, Ts=0.3)
    with pytest.raises(ValueError, match="D bounds reversed"):
        simulate_batch({"controller": ["pi"]}, D_min=0.5, D_max=0.1)
    with pytest.raises(ValueError, match="unknown scenario"):
        simulate_batch({"controller": ["pi"]}, "nope")


def test_a_window_longer_than_the_run_is_the_whole_run():
    # tau beyond the horizon never evicts a sample: capped at the horizon, exactly the single-run iP
    sc = get_scenario("light-step")
    res = simulate_batch({"controller": ["model-free"] * 2, "tau": [100.0, 50.0], "noise": [0.0, 0.0]}, sc,
                         record=True)
    np.testing.assert_array_equal(res.X[0], res.X[1])
    tr = simulate_many(sc, [ModelFreeController(tau=100.0)], noise=0.0)[0]
    np.testing.assert_allclose(res.X[0], tr.X, rtol=1e-9)
    with pytest.raises(ValueError, match="whole number from 2 to 10000"):
        simulate_batch({"controller": ["model-free"], "tau": [2.0]}, sc, Ts=0.0001)


def test_trajectory_of_a_batch_run_gives_its_metrics():
    sc = get_scenario("light-step")
    res = simulate_batch({"controller": ["pi", "model-based"]}, sc, D_min=0.05, D_max=0.4, record=True)
    for i in range(2):
        m = run_metrics(res.trajectory(i), sc.phases())
        assert m.time_at_bound == pytest.approx(res.metrics["time_at_bound"][i], rel=1e-12)
        assert m.batch_time == res.metrics["batch_time"][i]
    assert res.metrics["time_at_bound"][0] > 0
