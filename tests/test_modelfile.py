"""Model files (pbrlab.modelfile): exact round trip, the defaults of a field not written, every refusal one line."""

from __future__ import annotations

import dataclasses
import hashlib
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pbrlab.modelfile import FORMAT, ModelFile, ModelFileError, describe, parse_model, read_model, write_model
from pbrlab.models import PlantParams, SimplifiedModel, SimplifiedParams, TakacheModel

CLASSES = {"takache": PlantParams, "simplified": SimplifiedParams}


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def _scaled(cls, factor: float):
    """Every field of ``cls``'s defaults times ``factor``, where its rule and the joint checks allow it."""
    p = cls()
    for f in dataclasses.fields(cls):
        try:
            p = dataclasses.replace(p, **{f.name: getattr(p, f.name) * factor})
        except ValueError:
            pass
    return p


@pytest.mark.parametrize("model", ["takache", "simplified"])
def test_round_trip_is_exact_for_every_field(tmp_path, model):
    cls = CLASSES[model]
    params = _scaled(cls, 1.0 + 1e-13)  # digits a short repr would lose
    names = [f.name for f in dataclasses.fields(cls)]
    assert all(getattr(params, n) != getattr(cls(), n) for n in names)
    intervals = {n: (getattr(params, n) - 0.1 * abs(getattr(params, n)), getattr(params, n)) for n in names}
    fit = {"data": ["a.sqlite", "b.csv"], "sha256": ["0" * 64, "f" * 64], "objective": -1234.5678901234567,
           "sigma": np.float64(0.0101), "n": np.int64(500), "ok": True, "nested": {"x": (1, 2.5)}}
    mf = ModelFile(model, params, intervals, fit)
    path = write_model(tmp_path / "m.toml", mf)
    back = read_model(path)
    assert back == mf
    for f in dataclasses.fields(cls):  # bit for bit, not approximately
        assert getattr(back.params, f.name).hex() == getattr(params, f.name).hex()
    assert back.intervals == intervals and back.fit["nested"] == {"x": [1, 2.5]} and back.fit["n"] == 500
    assert back.path == str(path) and back.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    doc = tomllib.loads(path.read_text())
    assert doc["format"] == FORMAT and set(doc["params"]) == {f.name for f in dataclasses.fields(cls)}


@settings(max_examples=40, deadline=None)
@given(K=st.floats(1e-3, 1e4), Phi=st.floats(1e-9, 1e-5), rho=st.floats(0.0, 1.0))
def test_round_trip_property(tmp_path_factory, K, Phi, rho):
    mf = ModelFile("takache", PlantParams(K=K, Phi=Phi, rho_m=rho), {"K": (K / 2, K * 2)})
    path = write_model(tmp_path_factory.mktemp("m") / "m.toml", mf)
    assert read_model(path) == mf


def test_a_field_not_written_takes_the_table_default(tmp_path):
    path = _write(tmp_path / "m.toml", f'format = "{FORMAT}"\nmodel = "takache"\n[params]\nK = 156\n')
    mf = read_model(path)
    assert mf.params == dataclasses.replace(PlantParams(), K=156.0) and isinstance(mf.params.K, float)
    assert mf.intervals == {} and mf.fit == {}
    assert describe(mf)["changed"] == {"K": 156.0} and describe(mf)["sha256"] == mf.sha256
    bare = read_model(_write(tmp_path / "s.toml", f'format = "{FORMAT}"\nmodel = "simplified"\n'))
    assert bare.params == SimplifiedParams() and describe(bare)["changed"] == {}
    # write_model writes them all, so the file does not depend on the reader's defaults
    write_model(tmp_path / "all.toml", mf)
    assert len(tomllib.loads((tmp_path / "all.toml").read_text())["params"]) == len(dataclasses.fields(PlantParams))


def test_growth_model_is_the_model_of_the_parameters():
    mf = ModelFile("takache", PlantParams(K=156.0))
    m = mf.growth_model()
    assert isinstance(m, TakacheModel) and m.params is mf.params
    ref = TakacheModel(K=156.0)
    assert float(m.growth_rate(0.4, 500.0)) == float(ref.growth_rate(0.4, 500.0))
    assert float(m.growth_rate(0.4, 500.0)) != float(TakacheModel().growth_rate(0.4, 500.0))
    assert isinstance(ModelFile("simplified", SimplifiedParams(mu0=0.2)).growth_model(), SimplifiedModel)


BAD = [  # (text after format/model, the key the message names, a word of what is allowed)
    ('[params]\nKK = 1.0\n', "params: unknown key 'KK'", "allowed: L, b"),
    ('[param]\nK = 1.0\n', "file: unknown key 'param'", "allowed: format, model, params"),
    ('extra = 1\n', "file: unknown key 'extra'", "allowed"),
    ('[params]\nK = -1.0\n', "params.K", "> 0 µmol m^-2 s^-1"),
    ('[params]\nK = "120"\n', "params.K", "a real number"),
    ('[params]\nK = true\n', "params.K", "(a bool)"),
    ('[params]\nK = nan\n', "params.K", "finite"),
    ('[params]\nrho_m = 1.5\n', "params.rho_m", "<= 1"),
    ('[params]\nEa_slope = -100.0\n', "params:", "Ea fit must stay > 0"),
    ('params = 3\n', "params must be a table", "[params]"),
    ('[intervals]\nK = [130.0]\n', "intervals.K", "[low, high]"),
    ('[intervals]\nK = [130.0, 110.0]\n', "intervals.K", "low <= params.K = 120.0 <= high"),
    ('[intervals]\nK = [-1.0, 130.0]\n', "intervals.K", "> 0"),
    ('[intervals]\nKK = [1.0, 2.0]\n', "intervals: unknown key 'KK'", "allowed"),
    ('[intervals]\nK = ["a", 130.0]\n', "intervals.K", "a real number"),
    ('fit = 1\n', "fit must be a table", "[fit]"),
]


@pytest.mark.parametrize("body,where,allowed", BAD)
def test_bad_values_are_one_line_naming_file_and_key(tmp_path, body, where, allowed):
    path = _write(tmp_path / "bad.toml", f'format = "{FORMAT}"\nmodel = "takache"\n' + body)
    with pytest.raises(ModelFileError) as e:
        read_model(path)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{path}: ") and where in msg and allowed in msg, msg


@pytest.mark.parametrize("head,words", [
    ('model = "takache"\n', ["format: missing", FORMAT]),
    (f'format = "{FORMAT}"\n', ["model: missing", "takache"]),
    ('format = "pbrlab-model/2"\nmodel = "takache"\n', ["another version", FORMAT]),
    ('format = "something"\nmodel = "takache"\n', ["format is 'something'", FORMAT]),
    ('format = 1\nmodel = "takache"\n', ["format must be", FORMAT]),
    (f'format = "{FORMAT}"\nmodel = "monod"\n', ["model must be one of takache, simplified"]),
    (f'format = "{FORMAT}"\nmodel = "simplified"\n[params]\nK = 1.0\n', ["unknown key 'K'", "mu0"]),
    ('this is not toml', ["invalid TOML"]),
])
def test_format_and_model_refused(tmp_path, head, words):
    path = _write(tmp_path / "bad.toml", head)
    with pytest.raises(ModelFileError) as e:
        read_model(path)
    assert "\n" not in str(e.value) and str(e.value).startswith(str(path)) and all(w in str(e.value) for w in words)


def test_unreadable_paths(tmp_path):
    for path, words in ((tmp_path / "none.toml", "cannot read the model file"), (tmp_path, "is a directory")):
        with pytest.raises(ModelFileError, match=words):
            read_model(path)


def test_model_file_checks_its_arguments():
    with pytest.raises(ModelFileError, match="model must be one of takache, simplified"):
        ModelFile("plant", PlantParams())
    with pytest.raises(TypeError, match="params must be a pbrlab.models.SimplifiedParams"):
        ModelFile("simplified", PlantParams())
    with pytest.raises(ModelFileError, match=r"intervals.mu0 must be \[low, high\] with low <= params.mu0"):
        ModelFile("simplified", SimplifiedParams(), {"mu0": (0.2, 0.3)})
    with pytest.raises(ModelFileError, match="fit.x: None has no TOML form"):
        ModelFile("takache", PlantParams(), fit={"x": None})
    with pytest.raises(ModelFileError, match="fit: keys must be strings"):
        ModelFile("takache", PlantParams(), fit={1: 2})
    mf = ModelFile("takache", PlantParams(), {"K": np.array([100.0, 130.0])}, {"s": np.float32(0.5)})
    assert mf.intervals == {"K": (100.0, 130.0)} and type(mf.fit["s"]) is float


def test_write_is_atomic_and_refusals_write_nothing(tmp_path):
    path = tmp_path / "m.toml"
    write_model(path, ModelFile("takache", PlantParams(K=150.0)))
    before = path.read_bytes()
    with pytest.raises(ModelFileError, match="mf must be a pbrlab.modelfile.ModelFile"):
        write_model(path, PlantParams())
    with pytest.raises(ModelFileError, match="cannot write the model file"):
        write_model(tmp_path / "no" / "such" / "m.toml", ModelFile("takache", PlantParams()))
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["m.toml"]
    assert not math.isnan(read_model(path).params.K)


def test_the_example_is_the_issues_verification_plant():
    """examples/model-k130.toml: Table 1 with K x 1.3, Phi x 0.8, J_resp x 1.2 (issue 17, item 7), the rest Table 1."""
    mf = read_model(Path(__file__).resolve().parents[1] / "examples" / "model-k130.toml")
    t1 = PlantParams()
    changed = describe(mf)["changed"]
    assert changed == pytest.approx({"K": 1.3 * t1.K, "Phi": 0.8 * t1.Phi, "J_resp": 1.2 * t1.J_resp}, rel=1e-12)
    assert all(lo < getattr(mf.params, k) < hi for k, (lo, hi) in mf.intervals.items()) and set(mf.intervals) == set(
        changed)


def test_parse_model_reads_a_document_as_the_file_would():
    mf = ModelFile("simplified", SimplifiedParams(mu0=0.09), {"mu0": (0.08, 0.1)}, {"sigma": 0.01})
    assert parse_model(mf.document()) == mf and parse_model(mf.document()).path is None
    with pytest.raises(ModelFileError, match=r"^fit result: params.mu0 must be"):
        parse_model({**mf.document(), "params": {"mu0": -1.0}}, "fit result")
    with pytest.raises(ModelFileError, match="must be a table"):
        parse_model([1, 2], "x")


def test_a_utf8_bom_is_read_as_the_csv_reader_reads_it(tmp_path):
    body = f'format = "{FORMAT}"\nmodel = "takache"\n[params]\nK = 130.0\n'
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + body.encode("utf-8"))
    assert read_model(path).params == PlantParams(K=130.0)


@pytest.mark.parametrize("K", [1e308, 1e200])
def test_a_file_whose_growth_rate_overflows_is_refused_naming_it(tmp_path, K):
    # K = 1e308 is > 0 (its field's rule), yet the rate is not finite: simulate wrote NaN X from t = 0.1 h
    assert not np.isfinite(TakacheModel(PlantParams(K=K)).growth_rate(1.0, 500.0))
    path = _write(tmp_path / "k.toml", f'format = "{FORMAT}"\nmodel = "takache"\n[params]\nK = {K!r}\n')
    with pytest.raises(ModelFileError) as e:
        read_model(path)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"{path}: params: the growth rate is not finite (nan) at X = "), msg
