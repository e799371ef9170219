"""What decides D from measurements: the controller protocol and three designs."""

from .base import Bounds, Controller, LightBounds, Move, Sample
from .check import ControllerCheckError, check_controller
from .linearizing import LinearizingController
from .model_free import ModelFreeController, estimate_F, estimator_weights
from .pi import PIController

__all__ = ["Bounds", "Controller", "ControllerCheckError", "LightBounds", "LinearizingController",
           "ModelFreeController", "Move", "PIController", "Sample", "check_controller", "estimate_F",
           "estimator_weights"]
