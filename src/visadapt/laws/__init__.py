"""The three adaptive laws of the paper."""

from .controller import Controller
from .gains import GainMatrices, Gains
from .inverse_jacobian import InverseJacobianController
from .kinematic import KinematicController
from .robust import Robustness
from .step_result import StepResult
from .transpose_jacobian import TransposeJacobianController

CONTROLLERS = {
    "inverse-jacobian": InverseJacobianController,
    "transpose-jacobian": TransposeJacobianController,
    "kinematic": KinematicController,
}

__all__ = [
    "CONTROLLERS",
    "Controller",
    "GainMatrices",
    "Gains",
    "InverseJacobianController",
    "KinematicController",
    "Robustness",
    "StepResult",
    "TransposeJacobianController",
]
