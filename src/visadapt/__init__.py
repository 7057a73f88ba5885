"""visadapt: passivity-based adaptive visual servoing (H. Wang) for any URDF arm.

Adapts online to unknown camera (intrinsic and extrinsic), kinematic and dynamic
parameters, with the camera fixed and uncalibrated. Equation numbers refer to the paper.
Importing visadapt loads nothing else: each public name imports its module on first use
(numpy and Pinocchio with the model; Numba, SciPy, Meshcat, matplotlib when they are used).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

#: each public name and the module it lives in, imported on first use (PEP 562), so that
#: ``import visadapt`` and the CLI's start-up load nothing until a name is asked for
_EXPORTS = {
    "Gains": ".laws",
    "ImageRegressor": ".regressors.image",
    "InverseJacobianController": ".laws",
    "KinematicController": ".laws",
    "PinholeCamera": ".camera.pinhole",
    "RobotModel": ".model.robot",
    "Robustness": ".laws",
    "ServoLoop": ".servo",
    "StepResult": ".laws",
    "TransposeJacobianController": ".laws",
    "VisadaptError": ".errors",
    "load_robot": ".model.robot",
}

if TYPE_CHECKING:  # (for type checkers and IDEs: the names as if imported here)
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


def __getattr__(name: str):
    """The public name ``name``, imported from its module on first use."""
    if name not in _EXPORTS:
        raise AttributeError(f"module 'visadapt' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))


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
