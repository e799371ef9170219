"""Model parameters as frozen dataclasses (Tables 1 and 2 of Tebbani et al.).

A variant is made with :func:`dataclasses.replace`, which re-runs the checks::

    >>> import dataclasses
    >>> p = dataclasses.replace(PlantParams(), K=100.0)
    >>> p.K
    100.0

Each field carries its unit and its rule in its metadata (``dataclasses.fields(PlantParams)[0].metadata``
is ``{"unit": "m", "rule": {"low": 0.0, "low_open": True}}``): a parameter is added in one place,
its field, and :func:`pbrlab.models.kernels.pack` lays it out from the fields.

Every field is checked in ``__post_init__`` by :func:`pbrlab.checks.real` with its rule: a non-finite
or non-physical value raises :class:`ValueError` (a bool or a string :class:`TypeError`) naming the
field and what is allowed.

Units
-----
Time is in hours everywhere in pbrlab. Table 1 mixes units: with its values,
``Phi * Ea * G`` (mol/µmol x m^2/kg x µmol m^-2 s^-1) is a rate in
mol kg^-1 s^-1, and ``J_resp`` = J_NADH2/nu_NADH2-O2 = 3.19e-4 is read in the
same unit. The local rate J_O2 is therefore computed in mol kg^-1 s^-1 and
converted to hours once, with :data:`SECONDS_PER_HOUR`, when r_X is formed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from ..checks import real

SECONDS_PER_HOUR = 3600.0
"""The one unit conversion of the plant model: J_O2 [mol kg^-1 s^-1] -> per hour."""


def _field(default: float, unit: str, **rule: float | bool) -> Any:
    """A field with its default, unit and rule (keywords of :func:`pbrlab.checks.real`) in its metadata."""
    return field(default=default, metadata={"unit": unit, "rule": rule})


def _check_fields(obj: object) -> None:
    """Every field of the dataclass ``obj`` through :func:`pbrlab.checks.real` with its metadata; stored as float."""
    for f in fields(obj):  # type: ignore[arg-type]
        unit = f.metadata["unit"]
        x = real(f"{type(obj).__name__}.{f.name}", getattr(obj, f.name), "" if unit == "-" else unit,
                        **f.metadata["rule"])
        object.__setattr__(obj, f.name, x)


@dataclass(frozen=True)
class PlantParams:
    """Parameters of the Takache et al. (2012) plant, Table 1 of the paper.

    Attributes
    ----------
    L : float
        Reactor depth [m]. Table 1: 0.05.
    b : float
        Backward scattering fraction [-]. Table 1: 0.08.
    Ea_intercept, Ea_slope : float
        Mass absorption fit Ea(q0) = Ea_intercept + Ea_slope * ln(q0) [m^2 kg^-1],
        q0 in µmol m^-2 s^-1. Table 1: 337 and -28. ``log`` of Table 1 is read
        as the natural logarithm: over q0 in [100, 1000] it gives Ea from 208
        to 144 m^2/kg, which brackets the 151 of Table 2 (base 10 would give
        281..253).
    Es_intercept, Es_slope : float
        Mass scattering fit Es(q0) = Es_intercept + Es_slope * ln(q0) [m^2 kg^-1].
        Table 1: 708 and 28.9.
    q0_fit_min, q0_fit_max : float
        Light range [µmol m^-2 s^-1] over which the Ea/Es fits are used. Outside
        it the optical properties are held at their value at the nearest end
        (the acclimated pigment content does not grow without bound in the
        dark, nor vanish in strong light). Default [100, 1000], the range of
        the paper's Fig. 1 and simulations. The incident light q0 itself is
        never clipped.
    K : float
        Half-saturation constant of photosynthesis [µmol m^-2 s^-1]. Table 1: 120.
    K_R : float
        Respiration inhibition constant [µmol m^-2 s^-1]. Table 1: 6.
    Phi : float
        Mass quantum yield Phi' [mol µmol^-1]. Table 1: 1.12e-7.
    J_resp : float
        Specific respiration rate J_NADH2/nu_NADH2-O2 [mol kg^-1 s^-1]. Table 1:
        3.19e-4 (printed without unit; read in the unit of Phi*Ea*G).
    nu_O2X : float
        Stoichiometric coefficient nu_O2-X [-]. Table 1: 1.183.
    M_x : float
        C-molar mass of the biomass [kg C-mol^-1]. Table 1: 0.024.
    rho_m : float
        Maximum energetic yield [-]. Table 1: 0.8.
    """

    L: float = _field(0.05, "m", low=0.0, low_open=True)
    b: float = _field(0.08, "-", low=0.0, high=1.0)
    Ea_intercept: float = _field(337.0, "m^2 kg^-1")
    Ea_slope: float = _field(-28.0, "m^2 kg^-1")
    Es_intercept: float = _field(708.0, "m^2 kg^-1")
    Es_slope: float = _field(28.9, "m^2 kg^-1")
    q0_fit_min: float = _field(100.0, "µmol m^-2 s^-1", low=0.0, low_open=True)
    q0_fit_max: float = _field(1000.0, "µmol m^-2 s^-1")
    K: float = _field(120.0, "µmol m^-2 s^-1", low=0.0, low_open=True)
    K_R: float = _field(6.0, "µmol m^-2 s^-1", low=0.0, low_open=True)
    Phi: float = _field(1.12e-7, "mol µmol^-1", low=0.0, low_open=True)
    J_resp: float = _field(3.19e-4, "mol kg^-1 s^-1", low=0.0)
    nu_O2X: float = _field(1.183, "-", low=0.0, low_open=True)
    M_x: float = _field(0.024, "kg C-mol^-1", low=0.0, low_open=True)
    rho_m: float = _field(0.8, "-", low=0.0, high=1.0)

    def __post_init__(self) -> None:
        _check_fields(self)
        real("PlantParams.q0_fit_max", self.q0_fit_max, "µmol m^-2 s^-1", low=self.q0_fit_min)
        for q in (self.q0_fit_min, self.q0_fit_max):
            ea = self.Ea_intercept + self.Ea_slope * math.log(q)
            es = self.Es_intercept + self.Es_slope * math.log(q)
            if ea <= 0.0:
                raise ValueError(f"PlantParams: Ea(q0={q:g}) = {ea:g} m^2/kg; the Ea fit must stay > 0 "
                                 "over [q0_fit_min, q0_fit_max]")
            if es < 0.0:
                raise ValueError(f"PlantParams: Es(q0={q:g}) = {es:g} m^2/kg; the Es fit must stay >= 0 "
                                 "over [q0_fit_min, q0_fit_max]")


@dataclass(frozen=True)
class SimplifiedParams:
    """Parameters of the simplified (Cornet/Haldane) growth model, Table 2 of the paper.

    Attributes
    ----------
    mu0 : float
        Growth constant related to the maximal specific growth rate [h^-1].
        Table 2: 0.14 (the paper's robustness study also uses 0.07 and 0.21).
    mu_r : float
        Specific respiration rate [h^-1]. Table 2: 0.013.
    alpha_hat : float
        Linear scattering modulus of the simplified light model [-], in (0, 1]. Table 2: 0.71.
    Ea_hat : float
        Mass absorption coefficient [m^2 kg^-1]. Table 2: 151.
    K_I : float
        Light limitation constant [µmol m^-2 s^-1]. Table 2: 120.
    K_II : float
        Light inhibition constant [µmol m^-2 s^-1]. Table 2: 500.
    L : float
        Reactor depth [m]; the same 0.05 as Table 1.
    """

    mu0: float = _field(0.14, "h^-1", low=0.0)
    mu_r: float = _field(0.013, "h^-1", low=0.0)
    alpha_hat: float = _field(0.71, "-", low=0.0, low_open=True, high=1.0)
    Ea_hat: float = _field(151.0, "m^2 kg^-1", low=0.0, low_open=True)
    K_I: float = _field(120.0, "µmol m^-2 s^-1", low=0.0, low_open=True)
    K_II: float = _field(500.0, "µmol m^-2 s^-1", low=0.0, low_open=True)
    L: float = _field(0.05, "m", low=0.0, low_open=True)

    def __post_init__(self) -> None:
        _check_fields(self)
