"""A growth model as a TOML file that every layer reads: the plant of a run, the model of a law or an MPC.

The file (format ``pbrlab-model/1``)::

    format = "pbrlab-model/1"
    model = "takache"            # or "simplified"

    [params]                     # fields of PlantParams (or SimplifiedParams), each in its unit
    K = 156.0
    Phi = 9.0e-8

    [intervals]                  # optional: 95 % intervals [low, high] of fitted parameters
    K = [140.0, 170.0]

    [fit]                        # optional provenance: data files, their sha256, objective, sigma, ...
    data = ["run.sqlite"]

* ``format`` is required and versioned: a file of another version of the format is refused, naming the
  version this pbrlab reads.
* ``model`` is required: ``"takache"`` (:class:`~pbrlab.models.PlantParams`, Table 1) or ``"simplified"``
  (:class:`~pbrlab.models.SimplifiedParams`, Table 2).
* ``[params]``: **a field not written takes its Table 1 / Table 2 default**, so a hand-written file names
  only what differs from the paper (``K = 156.0`` alone is a plant). :func:`write_model` writes every field,
  so a written file does not depend on the defaults of the pbrlab that reads it. Each value is checked by its
  field's rule (the dataclass's metadata), then the joint checks of the dataclass (the optics fits).
* ``[intervals]``: for any fields, ``[low, high]`` in the field's unit, each end by the field's rule,
  ``low <= high``, the value of ``[params]`` inside. A sweep draws ``plant.<field>`` from them.
* ``[fit]``: free provenance, any TOML values (kept as read).

Every other key or section is refused (a misspelt field would otherwise silently take its default). Every
failure is one line, :class:`ModelFileError`: ``PATH: KEY: what is wrong and what is allowed``.
:func:`parse_model` reads a document already in memory (a fit's) by the same rules; :func:`describe` is what a
run records of a file it read.

Examples
--------
>>> import pathlib, tempfile
>>> from pbrlab.models import PlantParams
>>> mf = ModelFile("takache", PlantParams(K=156.0), intervals={"K": (140.0, 170.0)})
>>> with tempfile.TemporaryDirectory() as d:
...     _ = write_model(pathlib.Path(d) / "model.toml", mf)
...     back = read_model(pathlib.Path(d) / "model.toml")
>>> back == mf, back.params.K, back.intervals
(True, 156.0, {'K': (140.0, 170.0)})
>>> back.growth_model().params is back.params
True
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from . import checks
from .checks import show
from .io import read_toml, replace_atomically
from .models import Q0_MAX, X_MAX, PlantParams, SimplifiedModel, SimplifiedParams, TakacheModel

FORMAT = "pbrlab-model/1"
"""The format (and version) this pbrlab reads and writes."""
PARAMS: dict[str, type[PlantParams] | type[SimplifiedParams]] = {"takache": PlantParams,
                                                                   "simplified": SimplifiedParams}
"""Model name -> its parameter dataclass."""
MODELS: dict[str, type[TakacheModel] | type[SimplifiedModel]] = {"takache": TakacheModel,
                                                                  "simplified": SimplifiedModel}
"""Model name -> its growth model."""
KEYS = ("format", "model", "params", "intervals", "fit")
"""The top-level keys of a model file."""
HEADER = "# pbrlab model file: [params] in the units of PlantParams / SimplifiedParams (docs: modelling.md)\n"
"""The comment line :func:`write_model` starts a file with."""


class ModelFileError(ValueError):
    """A model file that cannot be read or written, or a :class:`ModelFile` that is not valid: one line."""


def _rule_check(where: str, cls: type, name: str, v: Any) -> float:
    """``v`` by the rule of field ``name`` of ``cls`` (its metadata), as the dataclass checks it."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    unit = f.metadata["unit"]
    return checks.real(where, v, "" if unit == "-" else unit, **f.metadata["rule"])


def _unknown(where: str, keys: Mapping[str, Any], allowed: tuple[str, ...]) -> None:
    for k in keys:
        if k not in allowed:
            raise ModelFileError(f"{where}: unknown key {show(k)}; allowed: {', '.join(allowed)}")


def _toml_value(where: str, v: Any) -> Any:
    """``v`` as TOML can hold it (numpy scalars to Python, tuples to lists), or ModelFileError."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, bool | int | float | str | datetime.date | datetime.time):
        return v
    if isinstance(v, list | tuple):
        return [_toml_value(f"{where}[{i}]", x) for i, x in enumerate(v)]
    if isinstance(v, Mapping):
        for k in v:
            if not isinstance(k, str):
                raise ModelFileError(f"{where}: keys must be strings, got {show(k)}")
        return {k: _toml_value(f"{where}.{k}", x) for k, x in v.items()}
    raise ModelFileError(f"{where}: {show(v)} has no TOML form (allowed: numbers, strings, booleans, dates, "
                         "lists and tables of them)")


@dataclasses.dataclass(frozen=True)
class ModelFile:
    """A growth model's parameters, with the intervals and provenance of a fit.

    Parameters
    ----------
    model : {"takache", "simplified"}
        The model: the Takache plant (Table 1) or the simplified model (Table 2).
    params : PlantParams or SimplifiedParams
        Its parameters (the dataclass of ``model``), each in its field's unit.
    intervals : Mapping of str to (float, float), optional
        95 % intervals ``(low, high)`` of fields of ``params`` [the field's unit]; each end obeys the
        field's rule, ``low <= high`` and the value of ``params`` lies inside. Default none.
    fit : Mapping, optional
        Provenance (data files, sha256, objective, sigma, ...): any values TOML holds. Default none.
    path : str, optional
        The file it was read from (not compared).
    sha256 : str, optional
        Hex digest of that file's bytes (not compared).

    Raises
    ------
    ValueError
        :class:`ModelFileError` naming the field and what is allowed (TypeError for ``params`` of the
        wrong class).
    """

    model: str
    params: PlantParams | SimplifiedParams
    intervals: Mapping[str, tuple[float, float]] = dataclasses.field(default_factory=dict)
    fit: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    path: str | None = dataclasses.field(default=None, compare=False)
    sha256: str | None = dataclasses.field(default=None, compare=False)

    def __post_init__(self) -> None:
        try:
            cls = PARAMS[checks.choice("model", self.model, tuple(PARAMS))]
        except (TypeError, ValueError) as exc:
            raise ModelFileError(str(exc)) from None
        checks.instance("params", self.params, cls, f"a pbrlab.models.{cls.__name__} (model {self.model!r})")
        if not isinstance(self.intervals, Mapping):
            raise ModelFileError(f"intervals must be a table of [low, high], got {show(self.intervals)}")
        names = tuple(f.name for f in dataclasses.fields(cls))
        _unknown("intervals", self.intervals, names)
        intervals = {}
        for name, pair in self.intervals.items():
            where = f"intervals.{name}"
            if isinstance(pair, np.ndarray):
                pair = pair.tolist()
            if not isinstance(pair, list | tuple) or len(pair) != 2:
                raise ModelFileError(f"{where} must be [low, high], got {show(pair)}")
            try:
                lo, hi = (_rule_check(where, cls, name, x) for x in pair)
            except (TypeError, ValueError) as exc:
                raise ModelFileError(str(exc)) from None
            value = getattr(self.params, name)
            if not lo <= value <= hi:
                raise ModelFileError(f"{where} must be [low, high] with low <= params.{name} = {value!r} <= high, "
                                     f"got {show(list(pair))}")
            intervals[name] = (lo, hi)
        if not isinstance(self.fit, Mapping):
            raise ModelFileError(f"fit must be a table, got {show(self.fit)}")
        object.__setattr__(self, "intervals", intervals)
        object.__setattr__(self, "fit", _toml_value("fit", self.fit))
        if self.path is not None and not isinstance(self.path, str):
            raise ModelFileError(f"path must be a string or None, got {show(self.path)}")

    def growth_model(self) -> TakacheModel | SimplifiedModel:
        """The model of these parameters: a :class:`~pbrlab.models.TakacheModel` or a
        :class:`~pbrlab.models.SimplifiedModel`."""
        if isinstance(self.params, PlantParams):
            return TakacheModel(self.params)
        return SimplifiedModel(self.params)

    def document(self) -> dict[str, Any]:
        """The TOML document :func:`write_model` writes: every field of ``params``, the intervals and the
        provenance (a section left out when empty)."""
        doc: dict[str, Any] = {"format": FORMAT, "model": self.model, "params": dataclasses.asdict(self.params)}
        if self.intervals:
            doc["intervals"] = {k: list(v) for k, v in self.intervals.items()}
        if self.fit:
            doc["fit"] = dict(self.fit)
        return doc


def _format(where: str, v: Any) -> None:
    if not isinstance(v, str):
        raise ModelFileError(f"{where} must be {FORMAT!r}, got {show(v)}")
    if v != FORMAT:
        other = v.startswith("pbrlab-model/")
        raise ModelFileError(f"{where} is {show(v)}, " + ("another version of the format; " if other else "")
                             + f"this pbrlab reads {FORMAT!r}")


def file_sha256(path: str | Path) -> str:
    """Hex digest (SHA-256) of a file's bytes, read in blocks of 1 MiB; OSError where it cannot be read.

    Parameters
    ----------
    path : str or Path
        The file.
    """
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_model(path: str | Path) -> ModelFile:
    """Read a model file (see the module doc for the format).

    Parameters
    ----------
    path : str or Path
        The TOML file.

    Returns
    -------
    ModelFile
        Its model, with ``path`` and ``sha256`` of the file.

    Raises
    ------
    ModelFileError
        One line, ``PATH: KEY: ...``: the file cannot be read or is not TOML, a key or section is unknown,
        ``format`` or ``model`` is missing or not allowed, a value breaks its field's rule.
    """
    p = Path(path)
    try:
        doc = read_toml(p, "model file")
        digest = file_sha256(p)
    except ValueError as exc:
        raise ModelFileError(str(exc)) from None
    except OSError as exc:  # vanished or changed between the two reads
        raise ModelFileError(f"{p}: cannot read the model file: {exc.strerror or exc}") from None
    return dataclasses.replace(parse_model(doc, str(p)), path=str(p), sha256=digest)


def parse_model(doc: Mapping[str, Any], source: str = "model") -> ModelFile:
    """The :class:`ModelFile` of a model file's document (the TOML as a mapping, or :meth:`ModelFile.document`).

    Parameters
    ----------
    doc : Mapping
        ``format``, ``model`` and the tables ``params``, ``intervals``, ``fit`` (see the module doc).
    source : str
        What the document came from, first in every message.

    Raises
    ------
    ModelFileError
        One line, ``SOURCE: KEY: ...``, as :func:`read_model`.
    """
    try:
        return _model_of(doc)
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"{source}: {exc}".replace("\n", " ")) from None


def _model_of(doc: Mapping[str, Any]) -> ModelFile:
    if not isinstance(doc, Mapping):
        raise ModelFileError(f"must be a table (a model file's document), got {show(doc)}")
    _unknown("file", doc, KEYS)
    for key in ("format", "model"):
        if key not in doc:
            raise ModelFileError(f"{key}: missing; a model file starts with format = {FORMAT!r} and "
                                 "model = \"takache\" or \"simplified\"")
    _format("format", doc["format"])
    cls = PARAMS[checks.choice("model", doc["model"], tuple(PARAMS))]
    names = tuple(f.name for f in dataclasses.fields(cls))
    tables = {}
    for key in ("params", "intervals", "fit"):
        v = doc.get(key, {})
        if not isinstance(v, Mapping):
            raise ModelFileError(f"{key} must be a table ([{key}]), got {show(v)}")
        tables[key] = v
    _unknown("params", tables["params"], names)
    values = {k: _rule_check(f"params.{k}", cls, k, v) for k, v in tables["params"].items()}
    try:
        params = cls(**values)
    except ValueError as exc:
        raise ModelFileError(f"params: {exc}") from None
    mf = ModelFile(doc["model"], params, tables["intervals"], tables["fit"])
    _finite_rate(mf)
    return mf


_PROBE_X = (0.0, 1e-3, 0.1, 1.0, 10.0, X_MAX)
"""Biomass concentrations [kg m^-3] where a model file's growth rate must be finite (the model's domain)."""
_PROBE_Q0 = (0.0, 1.0, 100.0, 1000.0, Q0_MAX)
"""Incident light values [µmol m^-2 s^-1] where a model file's growth rate must be finite."""


def _finite_rate(mf: ModelFile) -> None:
    """Refuse parameters, each within its field's rule, whose growth rate overflows on the model's domain."""
    X, q0 = (a.ravel() for a in np.meshgrid(_PROBE_X, _PROBE_Q0))
    with np.errstate(all="ignore"):
        r = np.asarray(mf.growth_model().growth_rate(X, q0), dtype=float)
    bad = np.flatnonzero(~np.isfinite(r))
    if bad.size:
        i = bad[0]
        raise ModelFileError(f"params: the growth rate is not finite ({float(r[i])!r}) at X = {X[i]:g} kg m^-3, "
                             f"q0 = {q0[i]:g} umol m^-2 s^-1: a value is too large or too small for the model")


def write_model(path: str | Path, mf: ModelFile) -> Path:
    """Write ``mf`` to ``path`` as a model file, atomically (:func:`pbrlab.io.replace_atomically`).

    Every field of the parameters is written (floats in full precision, so :func:`read_model` gives the
    same values back, bit for bit), then the intervals and the provenance where there are any.

    Parameters
    ----------
    path : str or Path
        The file (replaced whole, or left as it was on any failure).
    mf : ModelFile
        The model.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ModelFileError
        ``mf`` is not a ModelFile, or the file cannot be written (one line naming it).
    """
    import tomli_w

    if not isinstance(mf, ModelFile):
        raise ModelFileError(f"mf must be a pbrlab.modelfile.ModelFile, got {show(mf)}")
    text = HEADER + tomli_w.dumps(mf.document())

    def write(tmp: str) -> None:
        Path(tmp).write_text(text, encoding="utf-8")

    try:
        return replace_atomically(path, write)
    except OSError as exc:
        raise ModelFileError(f"{path}: cannot write the model file: {exc.strerror or exc}") from None


def describe(mf: ModelFile) -> dict[str, Any]:
    """What a run records of a model file in its settings: path, sha256, model and the fields that differ from
    the defaults (Table 1 / Table 2).

    Parameters
    ----------
    mf : ModelFile
        The model.
    """
    base = dataclasses.asdict(PARAMS[mf.model]())
    changed = {k: v for k, v in dataclasses.asdict(mf.params).items() if v != base[k]}
    return {"path": mf.path, "sha256": mf.sha256, "model": mf.model, "changed": changed}


__all__ = ["FORMAT", "HEADER", "KEYS", "MODELS", "PARAMS", "ModelFile", "ModelFileError", "describe", "file_sha256",
           "parse_model", "read_model", "write_model"]
