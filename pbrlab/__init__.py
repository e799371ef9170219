"""pbrlab: design, simulate and stress-test controllers of continuous microalgae photobioreactors.

The system is that of Tebbani, Titica, Join, Fliess and Dumur, "Model-based versus
model-free control designs for improving microalgae growth in a closed
photobioreactor". Units: h, kg m^-3, µmol m^-2 s^-1, h^-1 throughout.
"""

from . import numba_cache  # noqa: F401, I001  (first: a writable compile cache before any compiled function)
from .control import Bounds, LinearizingController, ModelFreeController, PIController, Sample
from .metrics import run_metrics
from .models import PlantParams, SimplifiedModel, SimplifiedParams, TakacheModel
from .registration import register_envs as _register_envs
from .scenarios import get_scenario
from .setpoint import Setpoint, optimal_setpoint
from .simulate import Trajectory, simulate, simulate_many

_register_envs()  # gymnasium.make("pbrlab/PBR-v0") after `import pbrlab` (gymnasium 1.x has no plugin entry points)

__version__ = "0.1.0"

__all__ = ["Bounds", "LinearizingController", "ModelFreeController", "PIController", "PlantParams", "Sample",
           "Setpoint", "SimplifiedModel", "SimplifiedParams", "TakacheModel", "Trajectory", "get_scenario",
           "optimal_setpoint", "run_metrics", "simulate", "simulate_many"]
