"""visadapt: passivity-based adaptive visual servoing (H. Wang) for any URDF arm.

Adapts online to unknown camera (intrinsic and extrinsic), kinematic and dynamic
parameters, with the camera fixed and uncalibrated. Equation numbers refer to the paper.
Importing visadapt loads numpy and Pinocchio only (Meshcat, matplotlib load lazily).
"""

from .camera.pinhole import PinholeCamera
from .errors import VisadaptError
from .laws import (
    Gains,
    InverseJacobianController,
    KinematicController,
    Robustness,
    StepResult,
    TransposeJacobianController,
)
from .model.robot import RobotModel, load_robot
from .regressors.image import ImageRegressor
from .servo import ServoLoop

__version__ = "0.1.0"


__all__ = [
    "Gains",
    "ImageRegressor",
    "InverseJacobianController",
    "KinematicController",
    "PinholeCamera",
    "RobotModel",
    "Robustness",
    "ServoLoop",
    "StepResult",
    "TransposeJacobianController",
    "VisadaptError",
    "load_robot",
]
