"""The public API's docstrings (numpydoc): every parameter documented, every numeric one with its unit.

The public API is the ``__all__`` of the modules in :data:`PUBLIC`: each function, each class
(its constructor's parameters) and each public method of those classes. numpydoc's validator
finds a missing docstring (GL08) and a parameter without a description (PR07); this file adds a
parameter of the signature left out of the docstring (PR01) and a documented parameter the
signature does not have (PR02). A dataclass (or a NamedTuple) may document its fields (its constructor's
parameters) under ``Attributes`` instead of ``Parameters``; a parameter named ``_x`` is not for
users and need not be documented; a Protocol has no constructor to document.

A parameter is numeric when its annotation or its documented type is a number or an array
(``float``, ``int``, ``ArrayLike``, ``ndarray``, ...); its description must then state a unit: a
bracketed unit such as ``[h]`` or ``[kg m^-3]``, or the words dimensionless, fraction or count.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import re

import pytest
from numpydoc.docscrape import get_doc_object
from numpydoc.validate import Validator, validate

PUBLIC = ("pbrlab", "pbrlab.control", "pbrlab.batch", "pbrlab.registry", "pbrlab.sweep", "pbrlab.models", "pbrlab.tune",
          "pbrlab.live.historian", "pbrlab.live.export", "pbrlab.live.requests", "pbrlab.live.security",
          "pbrlab.live.server", "pbrlab.live.faults", "pbrlab.dashboard", "pbrlab.live.runtime", "pbrlab.live.config",
          "pbrlab.live.gate", "pbrlab.live.tick",
          "pbrlab.live.safety", "pbrlab.live.memory", "pbrlab.optimal", "pbrlab.live.transport", "pbrlab.live.nodes",
          "pbrlab.live.opcua", "pbrlab.study.economic", "pbrlab.report.economic", "pbrlab.modelfile",
          "pbrlab.fit", "pbrlab.fit.experiment", "pbrlab.fit.data", "pbrlab.fit.predict", "pbrlab.fit.estimate",
          "pbrlab.fit.uncertainty", "pbrlab.fit.gauss_newton", "pbrlab.fit.result", "pbrlab.fit.synthetic",
          "pbrlab.fit.design", "pbrlab.study.calibration", "pbrlab.report.calibration",
          "pbrlab.models.backlight", "pbrlab.light_value", "pbrlab.control.growth_rate", "pbrlab.study.light",
          "pbrlab.report.light", "pbrlab.control.backlight", "pbrlab.study.backlight")
UNIT = re.compile(r"\[(?:-|[A-Za-zµ%°][^\]]*)\]|\b(?:dimensionless|fraction|count)\b")
NUMERIC_TYPES = {"float", "int", "integer", "number", "scalar", "real", "integral", "numbers.real", "numbers.integral",
                 "array_like", "array-like", "arraylike", "ndarray", "np.ndarray", "numpy.ndarray", "nd_array",
                 "np.float64", "np.int64"}


def _is_numeric(text: str) -> bool:
    """Whether a type (an annotation, or the type of a numpydoc entry) is a number or an array of numbers."""
    outer = text
    while True:  # what is inside brackets qualifies the outer type: Mapping[str, float] is no number
        inner = re.sub(r"\[[^\[\]]*\]|\([^()]*\)|\{[^{}]*\}", "", outer)
        if inner == outer:
            break
        outer = inner
    parts = re.split(r"\s*(?:\||\bor\b|,)\s*", outer.strip())
    return any(p.split(" ")[0].lower() in NUMERIC_TYPES for p in parts if p)


def _methods(cls: type) -> list[str]:
    """Names of the public methods pbrlab defines on ``cls`` or its pbrlab bases."""
    out = []
    for name in sorted(dir(cls)):
        if name.startswith("_"):
            continue
        owner = next((k for k in cls.__mro__ if name in k.__dict__), None)
        if owner is None or not owner.__module__.startswith("pbrlab"):
            continue
        attr = owner.__dict__[name]
        if isinstance(attr, staticmethod | classmethod) or inspect.isfunction(attr):
            out.append(f"{owner.__module__}.{owner.__qualname__}.{name}")
    return out


def _public_objects() -> list[str]:
    """Import paths of every public function, class and method (each once); ``!module`` for a failed import."""
    seen: dict[str, None] = {}
    for mod_name in PUBLIC:
        try:
            mod = importlib.import_module(mod_name)
        except Exception:  # reported by test_public_modules_import
            continue
        for name in getattr(mod, "__all__", ()):
            obj = getattr(mod, name, None)
            if not (inspect.isclass(obj) or inspect.isfunction(obj)):
                continue  # constants and tables have no parameters
            if not getattr(obj, "__module__", "").startswith("pbrlab"):
                continue
            seen[f"{obj.__module__}.{obj.__qualname__}"] = None
            if inspect.isclass(obj):
                seen.update(dict.fromkeys(_methods(obj)))
    return list(seen)


def _load(path: str) -> object:
    return Validator._load_obj(path)


def _problems(path: str) -> list[str]:
    """What is wrong with the parameters of the docstring of ``path``."""
    obj = _load(path)
    errors = [(code, msg) for code, msg in validate(path)["errors"] if code in {"GL08", "PR07"}]
    doc = Validator(get_doc_object(obj))
    documented = dict(doc.doc_all_parameters)
    params = [p for p in doc.signature_parameters if not p.startswith("_")]  # a `_field` is not for users
    if inspect.isclass(obj) and getattr(obj, "_is_protocol", False):
        params = []  # a Protocol is not constructed: no parameters
    elif inspect.isclass(obj) and (dataclasses.is_dataclass(obj) or (issubclass(obj, tuple)
                                                                      and hasattr(obj, "_fields"))):
        attrs = {n: (t, d) for names, t, d in doc.doc["Attributes"] for n in names.split(", ")}
        errors += [("PR07", f'Attribute "{n}" has no description') for n, (_, d) in attrs.items()
                   if n in params and n not in documented and not "".join(d).strip()]
        documented = {n: attrs[n] for n in params if n in attrs} | documented
    missing = [p for p in params if p.replace("\\", "") not in {d.replace("\\", "") for d in documented}]
    if missing:
        errors.append(("PR01", f"Parameters {missing} not documented"))
    unknown = [d for d in documented if d.replace("\\", "") not in doc.signature_parameters]
    if unknown:
        errors.append(("PR02", f"Unknown parameters {unknown}"))
    out = [f"{code} {msg}" for code, msg in errors]
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        sig = None
    for name, (type_, desc) in documented.items():
        bare = name.lstrip("*").replace("\\", "")
        ann = sig.parameters[bare].annotation if sig is not None and bare in sig.parameters else None
        ann_text = "" if ann in (None, inspect.Parameter.empty) else (ann if isinstance(ann, str) else
                                                                      inspect.formatannotation(ann))
        if not (_is_numeric(type_) or _is_numeric(ann_text)) or "bool" in (type_ + ann_text).lower():
            continue
        text = " ".join(desc)
        if not UNIT.search(text):
            out.append(f"UNIT numeric parameter {name!r} ({type_ or ann_text}) states no unit: {text!r}")
    return out


@pytest.mark.parametrize("module", PUBLIC)
def test_public_modules_import(module):
    importlib.import_module(module)


@pytest.mark.parametrize("path", _public_objects())
def test_parameters_documented_with_units(path):
    problems = _problems(path)
    assert not problems, f"{path}:\n  " + "\n  ".join(problems)


@pytest.mark.parametrize("desc, ok", [("Sampling period [h], > 0.", True), ("Light [µmol m^-2 s^-1].", True),
                                      ("Noise as a fraction of X.", True), ("Number of samples [count].", True),
                                      ("Gain, dimensionless.", True), ("[-], a ratio", True),
                                      ("Sampling period, > 0.", False), ("Within [0, 1].", False),
                                      ("See [1].", False), ("Fractional part.", False)])
def test_unit_rule(desc, ok):
    assert bool(UNIT.search(desc)) is ok


@pytest.mark.parametrize("text, numeric", [("float", True), ("float, optional", True), ("int", True),
                                           ("array_like, shape (n,)", True), ("ndarray", True),
                                           ("ArrayLike", True), ("NDArray[np.float64]", True),
                                           ("float | None", True), ("str", False), ("Bounds, optional", False),
                                           ("GrowthModel", False), ("Mapping[str, ArrayLike]", False),
                                           ('{"simpson", "trapezoid"}', False)])
def test_numeric_rule(text, numeric):
    assert _is_numeric(text) is numeric


def example_good(Ts: float, n: int, label: str, *, noise=0.0) -> None:
    """A documented function.

    Parameters
    ----------
    Ts : float
        Sampling period [h].
    n : int
        Samples [count].
    label : str
        A name.
    noise : float
        Standard deviation as a fraction of X.
    """


def example_bad(Ts: float, n, label: str) -> None:
    """A function documented badly.

    Parameters
    ----------
    Ts : float
        Sampling period.
    n : int
    gone : str
        Not a parameter.
    """


def test_the_check_tells_good_from_bad():
    assert _problems(f"{__name__}.example_good") == []
    problems = " | ".join(_problems(f"{__name__}.example_bad"))
    for what in ("PR01 Parameters ['label'] not documented", "PR02 Unknown parameters ['gone']",
                 'PR07 Parameter "n" has no description', "UNIT numeric parameter 'Ts' (float) states no unit",
                 "UNIT numeric parameter 'n' (int)"):
        assert what in problems, problems
