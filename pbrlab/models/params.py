"""Model parameters as frozen dataclasses (Tables 1 and 2 of Tebbani et al.).

A variant is made with :func:`dataclasses.replace`, which re-runs the checks::

    >>> import dataclasses
    >>> p = dataclasses.replace(PlantParams(), K=100.0)
    >>> p.K
    100.0

The unit of each field is in its metadata (``dataclasses.fields(PlantParams)[0].metadata["unit"]``
is ``"m"``).

Every field is checked in ``__post_init__``: a non-finite or non-physical value
raises :class:`ValueError` naming the field and what is allowed.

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
from dataclasses import dataclass, field

SECONDS_PER_HOUR = 3600.0
"""The one unit conversion of the plant model: J_O2 [mol kg^-1 s^-1] -> per hour."""


def _check(obj: object, name: str, *, low: float | None = None, low_open: bool = False,
           high: float | None = None, high_open: bool = False) -> None:
    value = getattr(obj, name)
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{type(obj).__name__}.{name} must be a real number, got {value!r}") from None
    bad = not math.isfinite(x)
    if low is not None:
        bad |= x <= low if low_open else x < low
    if high is not None:
        bad |= x >= high if high_open else x > high
    if bad:
        lo = "" if low is None else f"{'>' if low_open else '>='} {low:g}"
        hi = "" if high is None else f"{'<' if high_open else '<='} {high:g}"
        allowed = " and ".join(s for s in (lo, hi) if s) or "finite"
        raise ValueError(f"{type(obj).__name__}.{name} must be finite and {allowed}, got {value!r}")
    object.__setattr__(obj, name, x)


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

    L: float = field(default=0.05, metadata={"unit": "m"})
    b: float = field(default=0.08, metadata={"unit": "-"})
    Ea_intercept: float = field(default=337.0, metadata={"unit": "m^2 kg^-1"})
    Ea_slope: float = field(default=-28.0, metadata={"unit": "m^2 kg^-1"})
    Es_intercept: float = field(default=708.0, metadata={"unit": "m^2 kg^-1"})
    Es_slope: float = field(default=28.9, metadata={"unit": "m^2 kg^-1"})
    q0_fit_min: float = field(default=100.0, metadata={"unit": "µmol m^-2 s^-1"})
    q0_fit_max: float = field(default=1000.0, metadata={"unit": "µmol m^-2 s^-1"})
    K: float = field(default=120.0, metadata={"unit": "µmol m^-2 s^-1"})
    K_R: float = field(default=6.0, metadata={"unit": "µmol m^-2 s^-1"})
    Phi: float = field(default=1.12e-7, metadata={"unit": "mol µmol^-1"})
    J_resp: float = field(default=3.19e-4, metadata={"unit": "mol kg^-1 s^-1"})
    nu_O2X: float = field(default=1.183, metadata={"unit": "-"})
    M_x: float = field(default=0.024, metadata={"unit": "kg C-mol^-1"})
    rho_m: float = field(default=0.8, metadata={"unit": "-"})

    def __post_init__(self) -> None:
        for name in ("L", "K", "K_R", "Phi", "nu_O2X", "M_x", "q0_fit_min"):
            _check(self, name, low=0.0, low_open=True)
        _check(self, "b", low=0.0, high=1.0)
        _check(self, "rho_m", low=0.0, high=1.0)
        _check(self, "J_resp", low=0.0)
        for name in ("Ea_intercept", "Ea_slope", "Es_intercept", "Es_slope"):
            _check(self, name)
        _check(self, "q0_fit_max", low=self.q0_fit_min)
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

    mu0: float = field(default=0.14, metadata={"unit": "h^-1"})
    mu_r: float = field(default=0.013, metadata={"unit": "h^-1"})
    alpha_hat: float = field(default=0.71, metadata={"unit": "-"})
    Ea_hat: float = field(default=151.0, metadata={"unit": "m^2 kg^-1"})
    K_I: float = field(default=120.0, metadata={"unit": "µmol m^-2 s^-1"})
    K_II: float = field(default=500.0, metadata={"unit": "µmol m^-2 s^-1"})
    L: float = field(default=0.05, metadata={"unit": "m"})

    def __post_init__(self) -> None:
        _check(self, "mu0", low=0.0)
        _check(self, "mu_r", low=0.0)
        _check(self, "alpha_hat", low=0.0, low_open=True, high=1.0)
        for name in ("Ea_hat", "K_I", "K_II", "L"):
            _check(self, name, low=0.0, low_open=True)
