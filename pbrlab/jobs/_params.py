"""The parameter fields of a spec: nominal plant and model, draws, and the checks of drawn values.

:class:`ParamFields` reads ``plant`` and ``model`` (a model file or a table of fields,
:meth:`ParamFields.nominal`), the distributions of draws (:meth:`ParamFields.distribution`, a model file's
interval included) and checks drawn or swept values by the parameter dataclasses' own rules
(:meth:`ParamFields.physical`, :meth:`ParamFields.combinations`); a base of
:class:`pbrlab.jobs.fields.SpecReader`.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..checks import show
from ..modelfile import ModelFile, ModelFileError, read_model
from ..models import PlantParams, SimplifiedParams
from ._values import ValueReader

PARAMS = {"plant": PlantParams, "model": SimplifiedParams}
"""The parameter dataclasses whose fields a spec may set or draw (``plant.<field>``, ``model.<field>``)."""
NOMINAL = {"plant": "takache", "model": "simplified"}
"""The keys of a nominal parameter set (:meth:`ParamFields.nominal`) and the model of the model file each takes."""
DISTRIBUTIONS = ("uniform", "loguniform")
"""The distributions of a draw."""
INTERVAL = "interval"
"""The bounds of a draw that are the interval of its field in the nominal model file (``{uniform = "interval"}``)."""


class ParamFields(ValueReader):
    """The parameter fields of a spec (see the module's text); their state is the model files read and the
    nominal parameters.

    Parameters
    ----------
    source : str
        What the spec was read from (a file name), first in every message.
    """

    def __init__(self, source: str) -> None:
        super().__init__(source)
        self.files: dict[str, ModelFile] = {}
        """The model files read by :meth:`nominal`, by key (``plant``, ``model``)."""
        self.bases: dict[str, PlantParams | SimplifiedParams] = {}
        """The nominal parameters by key, the base of :meth:`physical` and :meth:`combinations`."""

    def flat(self, where: str, v: Any) -> list[tuple[str, Any]]:
        """Entries of a table of parameters; the dotted-key form plant.K = ... reads as "plant.K".

        Parameters
        ----------
        where : str
            The table.
        v : object
            Its value.
        """
        out: list[tuple[str, Any]] = []
        for k, w in self.table(where, v, None).items():
            if k in PARAMS and isinstance(w, Mapping):
                out += [(f"{k}.{name}", x) for name, x in w.items()]
            else:
                out.append((k, w))
        keys = [k for k, _ in out]
        for i, k in enumerate(keys):
            if k in keys[:i]:
                self.fail(self.key(where, k), "given twice")
        return out

    def nominal(self, where: str, table: Mapping[str, Any]) -> dict[str, dict[str, float]]:
        """The nominal plant and controller model of ``table``'s keys ``plant`` and ``model`` (those given).

        Each is the path of a model file (:func:`pbrlab.modelfile.read_model`; a relative path is read from the
        spec's folder), whose ``model`` must be that of the key (:data:`NOMINAL`), or a table of fields (the
        form a spec's ``to_dict`` writes); a field not given keeps Table 1 / Table 2's value. The files read are
        kept in :attr:`files` (for draws from their intervals), the parameters in :attr:`bases`.

        Parameters
        ----------
        where : str
            The table (``[sweep]``).
        table : Mapping
            The table.

        Returns
        -------
        dict
            Key -> every field of its parameters [the field's unit].
        """
        out: dict[str, dict[str, float]] = {}
        for key, model in NOMINAL.items():
            if key not in table:
                continue
            v, w, cls = table[key], self.key(where, key), PARAMS[key]
            allowed = f"the path of a {model!r} model file or a table of {cls.__name__} fields"
            if isinstance(v, str) and not v.strip():
                self.fail(w, f"must be {allowed}, got an empty string")
            if isinstance(v, str):
                path = Path(v) if Path(v).is_absolute() else Path(self.source).parent / v
                try:
                    mf = read_model(path)
                except ModelFileError as exc:
                    self.fail(w, str(exc))
                if mf.model != model:
                    self.fail(w, f"{path} holds a {mf.model!r} model; {key} takes a {model!r} model file "
                                 f"({cls.__name__})")
                self.files[key], params = mf, mf.params
            elif isinstance(v, Mapping):
                names = tuple(f.name for f in dataclasses.fields(cls))
                self.table(w, v, names)
                values = {k: self.number(f"{w}.{k}", x) for k, x in v.items()}  # each fails with its own key
                try:
                    params = cls(**values)
                except ValueError as exc:  # a joint rule of the fields
                    self.fail(w, str(exc))
            else:
                self.fail(w, f"must be {allowed}, got {show(v)}")
            self.bases[key] = params
            out[key] = dataclasses.asdict(params)
        return out

    def distribution(self, where: str, w: Any, column: str | None = None) -> tuple[str, float, float]:
        """``(dist, lo, hi)`` of ``{uniform = [lo, hi]}`` or ``{loguniform = [lo, hi]}`` (lo < hi; lo > 0 in log).

        ``{uniform = "interval"}`` (or loguniform) takes [lo, hi] from the ``[intervals]`` of the model file
        that :meth:`nominal` read for the column's key (``plant.K``: the file of ``plant``).

        Parameters
        ----------
        where : str
            The key.
        w : object
            The value.
        column : str, optional
            The column drawn (``plant.K``), for ``"interval"``.
        """
        if not isinstance(w, Mapping) or len(w) != 1 or next(iter(w)) not in DISTRIBUTIONS:
            self.fail(where, f"must be {{uniform = [lo, hi]}} or {{loguniform = [lo, hi]}}, got {show(w)}")
        ((dist, arg),) = w.items()
        if arg == INTERVAL and column is not None:
            arg = list(self.interval(where, column))
        if not isinstance(arg, list | tuple) or len(arg) != 2:
            self.fail(where, f"{dist} needs [lo, hi] or {INTERVAL!r} (a model file's), got {show(arg)}")
        lo, hi = (self.number(f"{where} {dist}", x) for x in arg)
        if dist == "loguniform" and lo <= 0:
            self.fail(where, f"loguniform needs lo > 0, got [{show(arg[0])}, {show(arg[1])}]")
        if lo >= hi:
            self.fail(where, f"{dist} needs lo < hi, got [{show(arg[0])}, {show(arg[1])}]")
        return dist, lo, hi

    def interval(self, where: str, column: str) -> tuple[float, float]:
        """The interval of ``column``'s field in the model file of its key (``plant.K``: ``[intervals] K`` of the
        file of ``plant``).

        Parameters
        ----------
        where : str
            The key.
        column : str
            ``plant.<field>`` or ``model.<field>``.
        """
        key, _, name = column.partition(".")
        mf = self.files.get(key)
        if mf is None:
            self.fail(where, f"{INTERVAL!r} draws from the [intervals] of the model file named by {key} = \"FILE\" "
                             f"in the spec's main table; no {key} model file is given")
        if name not in mf.intervals:
            has = ", ".join(mf.intervals) or "none"
            self.fail(where, f"the model file {mf.path} has no interval for {name} (intervals: {has})")
        return mf.intervals[name]

    def physical(self, where: str, column: str, v: float) -> None:
        """Fail unless ``v`` is an allowed value of a ``plant.<field>`` or ``model.<field>`` column (its
        dataclass's own check).

        Parameters
        ----------
        where : str
            The key.
        column : str
            The column.
        v : float
            The value [unit of the column].
        """
        prefix, name = column.split(".", 1)
        try:
            dataclasses.replace(self.bases.get(prefix) or PARAMS[prefix](), **{name: v})
        except ValueError as exc:
            self.fail(where, f"{v!r} is not allowed: {exc}")

    def combinations(self, where: str, box: Mapping[str, tuple[float, float]]) -> None:
        """Check the corners of a box of parameter columns: the joint checks (fit ranges) are bilinear, so the
        box is valid when its corners are. The fields outside the box are the nominal ones (:attr:`bases`).

        Parameters
        ----------
        where : str
            The tables, for the message.
        box : Mapping
            Column -> (least, largest value).
        """
        for prefix, cls in PARAMS.items():
            swept = {a.split(".", 1)[1]: sorted(set(r)) for a, r in box.items() if a.startswith(prefix + ".")}
            if len(swept) < 2:  # one column: its ends are checked by physical()
                continue
            for corner in itertools.product(*swept.values()):
                try:
                    dataclasses.replace(self.bases.get(prefix) or cls(), **dict(zip(swept, corner)))
                except ValueError as exc:
                    combo = ", ".join(f"{prefix}.{k} = {x!r}" for k, x in zip(swept, corner))
                    self.fail(where, f"the combination {combo} is not allowed: {exc}")


__all__ = ["DISTRIBUTIONS", "INTERVAL", "NOMINAL", "PARAMS", "ParamFields"]
