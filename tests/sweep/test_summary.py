"""Sweep summaries: cell statistics, summary.md / summary.json, figures and robustness regions."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pyarrow as pa
import pytest

from pbrlab.io import TMP_PREFIX
from pbrlab.report import sweep_figures as sf
from pbrlab.sweep.runner import run_sweep
from pbrlab.sweep.summary import (
    STATS,
    axis_unit,
    binned,
    cell_axes,
    cell_stats,
    group_rows,
    robustness_region,
    write_summary,
)

ROOT = Path(__file__).resolve().parents[2]
PNG = b"\x89PNG\r\n\x1a\n"

# label, model.mu0, offset_pct [%], washout, IAE [kg m^-3 h], total_variation_D [h^-1]; rows interleaved.
HAND = [
    ("B", 0.1, np.nan, False, 1.0, 1.0),
    ("A", 0.1, 0.5, False, 1.0, 0.1),
    ("A", 0.2, 0.2, False, 5.0, 0.5),
    ("A", 0.1, -1.5, False, 2.0, 0.2),
    ("B", 0.1, 0.3, False, 2.0, 1.0),
    ("A", 0.1, 2.0, False, 3.0, 0.3),
    ("A", 0.2, 0.4, True, 7.0, 0.7),
    ("A", 0.1, 0.0, False, 4.0, 0.4),
    ("B", 0.1, -0.9, False, 3.0, 1.0),
]


def table_of(rows, names=("label", "model.mu0", "offset_pct", "washout", "IAE", "total_variation_D")) -> pa.Table:
    cols = list(zip(*rows))
    return pa.table({n: pa.array(list(c)) for n, c in zip(names, cols)})


@pytest.fixture
def hand() -> pa.Table:
    return table_of(HAND)


def check_png(path: Path) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG and data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    assert width > 100 and height > 100 and path.stat().st_size > 1000


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """The 36-run example sweep; the runner writes its summary (data and text only)."""
    return run_sweep(ROOT / "examples" / "small.toml", tmp_path_factory.mktemp("s") / "small", progress=False)


def no_temporary_files(folder: Path) -> None:
    """Nothing left by pbrlab.io.replace_atomically (its temporary names start with TMP_PREFIX)."""
    assert not [p for p in folder.rglob("*") if p.name.startswith(TMP_PREFIX)]


def test_cell_stats_hand_computed(hand):
    s = cell_stats(hand, ["label", "model.mu0"])
    assert list(s) == ["label", "model.mu0", *STATS]
    # cells: labels in order of first appearance (B first), then mu0 ascending
    assert s["label"].tolist() == ["B", "A", "A"] and s["model.mu0"].tolist() == [0.1, 0.1, 0.2]
    expect = {
        "n": [3, 4, 2],
        "offset_pct_mean": [-0.3, 0.25, 0.3], "offset_pct_std": [0.6, 1.25, 0.1],
        "offset_pct_min": [-0.9, -1.5, 0.2], "offset_pct_max": [0.3, 2.0, 0.4],
        "offset_pct_p5": [-0.84, -1.275, 0.21], "offset_pct_p95": [0.24, 1.775, 0.39],
        "abs_offset_pct_mean": [0.6, 1.0, 0.3], "abs_offset_pct_median": [0.6, 1.0, 0.3],
        "abs_offset_pct_max": [0.9, 2.0, 0.4],
        "IAE_mean": [2.0, 2.5, 6.0], "total_variation_D_mean": [1.0, 0.25, 0.6],
        "total_variation_D_p95": [1.0, 0.385, 0.69],
        "washout_frac": [0.0, 0.0, 0.5],
        "success": [2 / 3, 0.5, 0.5],  # NaN offset fails; the washed-out run fails
    }
    for k, v in expect.items():
        np.testing.assert_allclose(s[k], v, rtol=0, atol=1e-12, err_msg=k)
    tight = cell_stats(hand, ["label"], offset_tol_pct=0.35)
    np.testing.assert_allclose(tight["success"], [1 / 3, 2 / 6])


def test_cell_stats_matches_numpy_per_group():
    rng = np.random.default_rng(1)
    n = 3000
    x = rng.normal(size=n)
    x[rng.random(n) < 0.05] = np.nan
    t = pa.table({"label": rng.choice(["p", "q", "r"], n), "g": rng.integers(0, 7, n).astype(float),
                  "offset_pct": x, "washout": rng.random(n) < 0.1, "IAE": rng.random(n),
                  "total_variation_D": rng.exponential(size=n)})
    s = cell_stats(t, ["label", "g"])
    lab, g = np.asarray(t.column("label").to_pylist()), t.column("g").to_numpy()
    for i in range(len(s["n"])):
        m = (lab == s["label"][i]) & (g == s["g"][i])
        v = x[m][~np.isnan(x[m])]
        assert s["n"][i] == m.sum()
        np.testing.assert_allclose([s["offset_pct_p5"][i], s["offset_pct_p95"][i], s["abs_offset_pct_median"][i]],
                                   [*np.percentile(v, [5, 95]), np.median(np.abs(v))], rtol=1e-12)
        np.testing.assert_allclose([s["offset_pct_mean"][i], s["offset_pct_std"][i]], [v.mean(), v.std()])
        np.testing.assert_allclose(s["total_variation_D_p95"][i], np.percentile(t.column("total_variation_D")
                                                                                .to_numpy()[m], 95))


def test_grouping_keeps_every_row_once(small):
    t = small.table
    for by in ([], ["label"], ["label", "model.mu0"], ["label", "model.mu0", "noise"], ["noise", "seed"]):
        s = cell_stats(t, by)
        assert s["n"].sum() == t.num_rows == 36
        inverse, keys = group_rows(t, by)
        assert inverse.shape == (36,) and all(len(v) == len(s["n"]) for v in keys.values())
    assert len(cell_stats(t, ["label", "model.mu0", "noise"])["n"]) == 18
    empty = cell_stats(t.slice(0, 0), ["label"])
    assert empty["n"].size == 0 and empty["success"].size == 0


def test_write_summary_hand_table(hand, tmp_path):
    spec = SimpleNamespace(name="hand", axes=["model.mu0"])
    path = write_summary(hand, spec, tmp_path)
    assert path == tmp_path / "summary.md"
    md = path.read_text()
    assert "# Sweep summary: hand" in md and "9 runs" in md
    assert "| label | runs | success [%] |" in md
    assert "| B | 3 | 66.7 | 0.600 | 0.900 | 0.0 |" in md and "| A | 6 | 50.0 |" in md
    assert "model.mu0 [h^-1]" in md and "| A | 0.2 | 2 | 50.0 |" in md
    assert "Figures" not in md  # the summary draws nothing
    data = json.loads((tmp_path / "summary.json").read_text(), parse_constant=pytest.fail)
    assert data["per_label"]["label"] == ["B", "A"] and data["per_label"]["success"][1] == 0.5
    assert data["per_label"]["offset_pct_mean"][0] == pytest.approx(-0.3)
    assert data["cells"]["n"] == [3, 4, 2] and data["units"]["IAE_mean"] == "kg m^-3 h"
    assert data["figures"] == []
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["summary.json", "summary.md"]
    # the report draws the figures beside it and lists them in both files
    paths = sf.draw_summary_figures(hand, spec, tmp_path)
    data = json.loads((tmp_path / "summary.json").read_text())
    assert data["figures"] == ["figures/offset_vs_model_mu0.png", "figures/distribution_offset_pct.png"]
    assert [tmp_path / f for f in data["figures"]] == paths
    md2 = (tmp_path / "summary.md").read_text()
    assert md2.startswith(md) and md2[len(md):].startswith("\n## Figures\n")
    for f in data["figures"]:
        check_png(tmp_path / f)
    assert md2.endswith("## Figures\n\n- [offset_vs_model_mu0.png](figures/offset_vs_model_mu0.png)\n"
                        "- [distribution_offset_pct.png](figures/distribution_offset_pct.png)\n")
    assert sorted(p.name for p in tmp_path.rglob("*")) == sorted(
        ["summary.md", "summary.json", "figures", "offset_vs_model_mu0.png", "distribution_offset_pct.png"])
    sf.draw_summary_figures(hand, spec, tmp_path)  # a rerun replaces them
    assert (tmp_path / "summary.md").read_text() == md2
    write_summary(hand, spec, tmp_path, figures=[tmp_path / "figures" / "x.png", "figures/y.png"])
    assert json.loads((tmp_path / "summary.json").read_text())["figures"] == ["figures/x.png", "figures/y.png"]


def test_runner_writes_summary(small):
    out, t = small.out, small.table
    md = (out / "summary.md").read_text()
    off, wash = t.column("offset_pct").to_numpy(), t.column("washout").to_numpy()
    lab = np.asarray(t.column("label").to_pylist())
    for label in ("model-based", "model-free", "pi"):
        m = lab == label
        pct = 100 * np.mean((np.abs(off[m]) < 1.0) & ~wash[m])
        assert f"| {label} | 12 | {pct:.1f} |" in md
    assert "## Per cell (label x model.mu0 x noise)" in md and "noise [fraction of X]" in md
    assert not (out / "figures").exists()  # the runner draws nothing
    data = json.loads((out / "summary.json").read_text())
    assert data["n_runs"] == 36 and data["cell_axes"] == ["model.mu0", "noise"] and data["figures"] == []
    no_temporary_files(out)


def test_summary_figures_of_a_sweep(small, tmp_path):
    out = tmp_path / "small"
    paths = sf.draw_summary_figures(small.table, SimpleNamespace(name="small", axes=["model.mu0", "noise"]), out)
    names = sorted(p.name for p in (out / "figures").iterdir())
    assert names == ["IAE_model_mu0_noise.png", "abs_offset_model_mu0_noise.png", "distribution_offset_pct.png",
                     "offset_vs_model_mu0.png", "success_model_mu0_noise.png"]
    assert sorted(p.name for p in paths) == names
    for name in names:
        check_png(out / "figures" / name)
    data = json.loads((out / "summary.json").read_text())
    assert sorted(data["figures"]) == sorted(f"figures/{n}" for n in names)
    no_temporary_files(out)


def test_units_come_from_the_registry():
    from pbrlab.registry import RUN_UNITS

    assert axis_unit("a") == RUN_UNITS["a"] == "kg m^-3"
    assert axis_unit("plant.K") == "µmol m^-2 s^-1" and axis_unit("model.mu0") == "h^-1"
    assert axis_unit("Ts") == "h" and axis_unit("noise") == "fraction of X" and axis_unit("nothing") == ""


def test_many_axes_give_marginals_and_binned_random_axes(tmp_path):
    rng = np.random.default_rng(2)
    n = 1200
    t = pa.table({"label": np.repeat(["x", "y"], n // 2), "model.mu0": rng.choice([0.1, 0.2], n),
                  "noise": rng.choice([0.0, 0.01, 0.02], n), "plant.K": rng.uniform(80, 160, n),
                  "offset_pct": rng.normal(size=n), "washout": np.zeros(n, bool), "IAE": rng.random(n),
                  "total_variation_D": rng.random(n)})
    assert binned(t, "model.mu0") is t
    assert np.unique(binned(t, "plant.K").column("plant.K").to_numpy()).size == 10
    write_summary(t, SimpleNamespace(name="m", axes=["model.mu0", "noise", "plant.K"]), tmp_path)
    md = (tmp_path / "summary.md").read_text()
    assert "Per cell" not in md
    for axis in ("model.mu0 [h^-1]", "noise [fraction of X]", "plant.K [µmol m^-2 s^-1]"):
        assert f"## Marginal over {axis.split()[0]}" in md and axis in md
    data = json.loads((tmp_path / "summary.json").read_text())
    assert data["cells"] is None and len(data["marginals"]["plant.K"]["n"]) == 20
    assert sum(data["marginals"]["noise"]["n"]) == n
    sf.draw_summary_figures(t, SimpleNamespace(name="m", axes=["model.mu0", "noise", "plant.K"]), tmp_path)
    check_png(tmp_path / "figures" / "success_model_mu0_noise.png")


def test_cell_axes_leave_out_tunings_spelled_in_labels():
    t = pa.table({"label": ["mb lam=0.5", "mb lam=0.5", "mb lam=1", "mb lam=1", "pi", "pi"],
                  "lam": [0.5, 0.5, 1.0, 1.0, 1.0, 1.0], "model.mu0": [0.1, 0.2] * 3})
    assert cell_axes(t, ["lam", "model.mu0", "absent"]) == ["model.mu0"]


def test_robustness_region_area_fraction():
    rows = []
    for x in (1.0, 2.0):
        for y in (10.0, 20.0, 30.0):
            for seed in range(2):
                fail = x == 2.0 and y == 30.0 and seed == 1
                rows.append(("A", x, y, 5.0 if fail else 0.1, False, 1.0, x + y + seed))
                if x == 1.0:
                    rows.append(("B", x, y, 0.2, False, 1.0, 1.0))
    t = table_of(rows, ("label", "model.mu0", "noise", "offset_pct", "washout", "IAE", "total_variation_D"))
    r = robustness_region(t, "model.mu0", "noise")
    assert r["x_values"].tolist() == [1.0, 2.0] and r["y_values"].tolist() == [10.0, 20.0, 30.0]
    a, b = r["labels"]["A"], r["labels"]["B"]
    assert a["success"].shape == (3, 2) and a["success"][2, 1] == 0.5 and np.all(a["success"][:2] == 1)
    assert a["area_fraction"] == pytest.approx(5 / 6) and b["area_fraction"] == 1.0
    np.testing.assert_allclose(a["pump_movement"], [[11.5, 12.5], [21.5, 22.5], [31.5, 32.5]])
    assert np.isnan(b["success"][:, 1]).all() and b["n"].tolist() == [[2, 0], [2, 0], [2, 0]]
    assert robustness_region(t, "model.mu0", "noise", offset_tol_pct=0.15)["labels"]["B"]["area_fraction"] == 0


def test_figure_functions(hand, tmp_path):
    from matplotlib.figure import Figure

    rng = np.random.default_rng(3)
    n = 240
    t = pa.table({"label": np.tile(["a", "b"], n // 2), "model.mu0": np.repeat([0.07, 0.14, 0.21], n // 3),
                  "noise": np.tile([0.0, 0.01, 0.02, 0.03], n // 4), "offset_pct": rng.normal(size=n),
                  "washout": rng.random(n) < 0.2, "IAE": rng.random(n), "total_variation_D": rng.random(n)})
    by_mu = cell_stats(t, ["label", "model.mu0"])
    figs = [sf.offset_vs_param(by_mu, "model.mu0"),
            sf.offset_vs_param(cell_stats(t, ["label", "model.mu0", "noise"]), "model.mu0", split="noise"),
            *(sf.heatmap(cell_stats(t, ["label", "model.mu0", "noise"]), "model.mu0", "noise", v)
              for v in ("success", "abs_offset", "IAE")),
            sf.distributions(t), sf.distributions(hand, "IAE")]
    assert all(isinstance(f, Figure) for f in figs)
    assert "[h$^{-1}$]" in figs[0].axes[0].get_xlabel() and "[%]" in figs[0].axes[0].get_ylabel()
    assert figs[2].axes[0].get_title() == "a" and figs[2].get_suptitle().startswith("Success fraction")
    with pytest.raises(ValueError, match="regroup"):
        sf.offset_vs_param(cell_stats(t, ["label", "model.mu0", "noise"]), "model.mu0")
    with pytest.raises(ValueError, match="unknown value"):
        sf.heatmap(cell_stats(t, ["label", "model.mu0", "noise"]), "model.mu0", "noise", "nope")
    paths = sf.draw_sweep_figures(t, by_mu, ["model.mu0", "noise"], tmp_path / "f")
    assert [p.name for p in paths] == ["offset_vs_model_mu0.png", "success_model_mu0_noise.png",
                                       "abs_offset_model_mu0_noise.png", "IAE_model_mu0_noise.png",
                                       "distribution_offset_pct.png"]
    for p in paths:
        check_png(p)
    assert [p.name for p in sf.draw_sweep_figures(t, None, [], tmp_path / "g")] == ["distribution_offset_pct.png"]


def test_summary_module_does_not_load_matplotlib():
    code = "import sys, pbrlab.sweep.summary; sys.exit('matplotlib' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
