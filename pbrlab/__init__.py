"""pbrlab: design, simulate and stress-test controllers of continuous microalgae photobioreactors.

The system is that of Tebbani, Titica, Join, Fliess and Dumur, "Model-based versus
model-free control designs for improving microalgae growth in a closed
photobioreactor". Units: h, kg m^-3, µmol m^-2 s^-1, h^-1 throughout.

``import pbrlab`` loads nothing but this file: each name below is imported on first use (PEP 562),
numba when a compiled function is first needed (:mod:`pbrlab.jit`), and Gymnasium's registration of
``pbrlab/PBR-v0`` happens when gymnasium is (or already was) imported (:mod:`pbrlab.registration`).
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

from .registration import register_when_imported as _register_when_imported

if TYPE_CHECKING:  # the names of _NAMES, for type checkers and for import-linter (an import of pbrlab is theirs)
    from .control import Bounds, LinearizingController, ModelFreeController, PIController, Sample
    from .metrics import run_metrics
    from .models import PlantParams, SimplifiedModel, SimplifiedParams, TakacheModel
    from .scenarios import get_scenario
    from .setpoint import Setpoint, optimal_setpoint
    from .simulate import Trajectory, simulate, simulate_many

__version__ = "0.1.0"

_NAMES = {
    "Bounds": "control", "LinearizingController": "control", "ModelFreeController": "control",
    "PIController": "control", "Sample": "control",
    "run_metrics": "metrics",
    "PlantParams": "models", "SimplifiedModel": "models", "SimplifiedParams": "models", "TakacheModel": "models",
    "get_scenario": "scenarios",
    "Setpoint": "setpoint", "optimal_setpoint": "setpoint",
    "Trajectory": "simulate", "simulate": "simulate", "simulate_many": "simulate",
}
"""Each public name and the module of pbrlab it comes from (the imports under TYPE_CHECKING say the same)."""

__all__ = ["Bounds", "LinearizingController", "ModelFreeController", "PIController", "PlantParams", "Sample",
           "Setpoint", "SimplifiedModel", "SimplifiedParams", "TakacheModel", "Trajectory", "get_scenario",
           "optimal_setpoint", "run_metrics", "simulate", "simulate_many"]


def __getattr__(name: str) -> Any:
    """A public name (imported from its module now), or a submodule of pbrlab."""
    if name in _NAMES:
        value = getattr(importlib.import_module(f".{_NAMES[name]}", __name__), name)
        globals()[name] = value
        return value
    if not name.startswith("__"):
        try:
            return importlib.import_module(f".{name}", __name__)
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_NAMES})


class _Package(types.ModuleType):
    """pbrlab's module type: ``pbrlab.simulate`` stays the function when its module is imported first."""

    def __setattr__(self, name: str, value: Any) -> None:
        if isinstance(value, types.ModuleType) and _NAMES.get(name) == name:
            return  # the import system binding the submodule pbrlab.simulate: the name is the function's
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
_register_when_imported()  # gymnasium.make("pbrlab/PBR-v0") after `import gymnasium, pbrlab`, in either order
