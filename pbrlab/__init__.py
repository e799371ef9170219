"""pbrlab: design, simulate and stress-test controllers of continuous microalgae photobioreactors.

The system is that of Tebbani, Titica, Join, Fliess and Dumur, "Model-based versus
model-free control designs for improving microalgae growth in a closed
photobioreactor". Units: h, kg m^-3, µmol m^-2 s^-1, h^-1 throughout.
"""

from .models import PlantParams, SimplifiedModel, SimplifiedParams, TakacheModel
from .setpoint import Setpoint, optimal_setpoint

__version__ = "0.1.0"

__all__ = ["PlantParams", "Setpoint", "SimplifiedModel", "SimplifiedParams", "TakacheModel",
           "optimal_setpoint"]
