"""The studies past the paper: the shipped robustness spec and the followed-setpoint study."""

from pathlib import Path

import numpy as np
import pytest

from pbrlab.study.beyond import followed_setpoint_study, robustness_spec
from pbrlab.sweep.spec import load_spec

ROOT = Path(__file__).resolve().parents[1]


def test_the_example_spec_is_the_reproduced_study():
    # examples/robustness.toml is what `pbrlab reproduce` runs: same normalized spec, same rows.
    example = load_spec(ROOT / "examples" / "robustness.toml")
    study = robustness_spec()
    assert example.digest == study.digest and example.n_runs == 21 * 11 * 100 * 3
    rows_a, rows_b = example.rows(1000, 1100), study.rows(1000, 1100)
    for k in rows_a:
        np.testing.assert_array_equal(rows_a[k], rows_b[k])


def test_followed_study_accounts_for_every_run():
    f = followed_setpoint_study(seeds=2)
    assert [(r["scenario"], r["controller"]) for r in f.rows] == [
        (s, k) for s in ("daylight", "daylight-followed") for k in ("model-based", "model-free", "pi")]
    for r in f.rows:
        assert r["runs"] == 2 and r["washout"] == 0
        t, X, D = f.trajectories[r["scenario"], r["controller"]]
        assert t.shape == X.shape == D.shape == (501,)
    # gain_pct is the relative difference of the two rows it names
    by = {(r["scenario"], r["controller"]): r for r in f.rows}
    a, b = by["daylight", "pi"]["net"], by["daylight-followed", "pi"]["net"]
    assert f.gain_pct("pi", "net") == 100 * (b - a) / a


def test_robustness_study_runs_into_the_folder_it_is_given(tmp_path):
    from pbrlab.study.beyond import BIAS_NOISE_LEVELS, CONTROLLERS, robustness_study
    from pbrlab.sweep.store import load_results

    spec = robustness_spec(mu0_points=3, noise_points=6, seeds=2)  # noise 0, 1, ..., 5 %
    r = robustness_study(tmp_path / "sweep", spec)
    assert r.out == tmp_path / "sweep" and (r.out / "summary.md").is_file()
    assert not (r.out / "figures").exists()  # computed, not drawn
    assert r.table.num_rows == spec.n_runs == 3 * 6 * 2 * 3
    assert load_results(r.out).column("offset_pct").to_pylist() == r.table.column("offset_pct").to_pylist()
    # the shares and means the report prints, recomputed straight from the rows
    label = np.asarray(r.table.column("label").to_pylist())
    noise = r.table.column("noise").to_numpy()
    off = r.table.column("offset_pct").to_numpy()
    ok = (np.abs(off) < 1.0) & ~r.table.column("washout").to_numpy()
    tv = r.table.column("total_variation_D").to_numpy()
    assert [row["noise"] for row in r.noise_rows] == pytest.approx([0.0, 0.01, 0.02, 0.03, 0.04, 0.05])
    for row in r.noise_rows:
        for kind in CONTROLLERS:
            m = (label == kind) & np.isclose(noise, row["noise"])
            assert row["success_pct"][kind] == pytest.approx(100 * ok[m].mean(), rel=1e-12)
            assert row["pump_movement"][kind] == pytest.approx(tv[m].mean(), rel=1e-12)
    for row in r.bias_rows:
        for level, s in zip(row["levels"], BIAS_NOISE_LEVELS):
            m = (label == row["controller"]) & np.isclose(noise, s)
            assert level["offset_mean"] == pytest.approx(off[m].mean(), rel=1e-12)
    for kind in CONTROLLERS:
        pm = r.per_kind[kind]["pump_movement"]
        assert len(pm) == 6 and pm[r.one_pct] == pytest.approx(r.noise_rows[1]["pump_movement"][kind], rel=1e-12)


# -- the report's friction (issue 16 item 9) ------------------------------------------------------------------------
def test_the_compute_time_printed_counts_the_studies_past_the_paper():
    from types import SimpleNamespace

    from pbrlab.report.reproduce import timing

    # a warm run: the paper's runs 0.2 s, the robustness map and the followed setpoint 21.8 s
    study = SimpleNamespace(seconds={"total": 0.2, "setpoints": 0.01})
    beyond = SimpleNamespace(seconds=21.8, runs=69300, followed=SimpleNamespace(seeds=20))
    line = timing(study, beyond, 3.0)
    assert line.startswith("compute 22.0 s (the paper's runs 0.2 s, the studies past the paper 21.8 s)"), line
    assert line.endswith("figures and files 3.0 s")
    assert "69300 + 120 closed loops" in timing(study, beyond, 3.0, detail=True)
    assert timing(study, None, 1.0).startswith("compute 0.2 s (the paper's runs 0.2 s)")


def test_fig1_gives_the_productivity_in_kg():
    from pbrlab import TakacheModel
    from pbrlab.report.figures import setpoint_figure
    from pbrlab.setpoint import optimal_setpoint

    sp = optimal_setpoint(TakacheModel(), [100.0, 600.0])
    fig = setpoint_figure({"plant": sp})
    ax = fig.axes[2]
    assert "kg m" in ax.get_ylabel() and "[g m" not in ax.get_ylabel()
    np.testing.assert_array_equal(ax.get_lines()[0].get_ydata(), sp.P)  # kg m^-3 h^-1, as Setpoint.P


@pytest.mark.parametrize("light", [False, True], ids=["fig3-7", "fig5"])
def test_the_response_legend_covers_no_panel(light):
    from types import SimpleNamespace

    from pbrlab.report.figures import response_figure

    t = np.linspace(0.0, 50.0, 501)
    runs = {f"run {i}": SimpleNamespace(t=t, X=0.17 + 0.01 * i + 0.2 * (t > 30), D=np.full(t.size, 0.05 * i),
                                        y_ref=0.17 + 0.2 * (t > 30), q0=np.full(t.size, 600.0)) for i in range(5)}
    fig = response_figure(runs, "title", light=light)
    fig.draw_without_rendering()  # runs the constrained layout, as saving does
    legends = fig.legends + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    assert len(legends) == 1 and len(legends[0].get_texts()) == 6  # the reference and the five runs
    box = legends[0].get_window_extent()
    for ax in fig.axes:
        assert not box.overlaps(ax.get_window_extent()), "the legend lies over a panel"
    title = fig.get_suptitle()
    texts = [t for t in fig.texts if t.get_text() == title]
    assert len(texts) == 1 and not box.overlaps(texts[0].get_window_extent()), "the legend lies over the title"


@pytest.mark.parametrize("call, exc, match", [
    (lambda: followed_setpoint_study(seeds=10**9), ValueError, r"^seeds must be an integer >= 1 and <= 10000"),
    (lambda: followed_setpoint_study(seeds=2.0), TypeError, r"^seeds must be an integer"),
    (lambda: followed_setpoint_study(noise="0.01"), TypeError, r"^noise must be a real number >= 0"),
    (lambda: followed_setpoint_study(noise=float("nan")), ValueError, r"^noise must be finite and >= 0"),
], ids=["seeds huge", "seeds float", "noise string", "noise nan"])
def test_the_studies_check_their_arguments_up_front(call, exc, match):
    with pytest.raises(exc, match=match):
        call()


def test_the_paper_study_checks_its_arguments_up_front():
    from pbrlab.study.paper import controller_specs, run_study

    with pytest.raises(TypeError, match=r"^Ts must be a real number > 0 h, got '0.1'$"):
        controller_specs("0.1")
    with pytest.raises(TypeError, match=r"^bounds must be a pbrlab.control.Bounds"):
        controller_specs(bounds=(0.0, 0.5))
    with pytest.raises(TypeError, match=r"^Ts must .*\(a bool\)$"):
        run_study(Ts=True)
    with pytest.raises(TypeError, match=r"^progress must be a function"):
        run_study("verbose")
    assert [s.key for s in controller_specs()] == [s.key for s in controller_specs(0.1)]  # config's Ts = 0.1 h
