"""visadapt: passivity-based adaptive visual servoing (H. Wang) for any URDF arm.

Adapts online to unknown camera (intrinsic and extrinsic), kinematic and dynamic
parameters, with the camera fixed and uncalibrated. Equation numbers refer to the paper.
Importing visadapt loads numpy and Pinocchio only (Meshcat, matplotlib load lazily).
"""

from .camera import PinholeCamera
from .controllers import (
    Gains,
    InverseJacobianController,
    KinematicController,
    Robustness,
    StepResult,
    TransposeJacobianController,
)
from .errors import VisadaptError
from .regressors.image import ImageRegressor
from .robot import RobotModel, load_robot

__version__ = "0.1.0"


def __getattr__(name):
    """``visadapt.ServoLoop``: the servo loop for a real arm (:mod:`visadapt.servo`), imported
    on first use."""
    if name == "ServoLoop":
        from .servo import ServoLoop

        return ServoLoop
    raise AttributeError(f"module 'visadapt' has no attribute {name!r}")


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
