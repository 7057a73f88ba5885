"""The robot: a URDF (or an example-robot-data name) as a fixed-base Pinocchio model with an
end-effector frame and feature points (:mod:`.robot`), read and checked by :mod:`.urdf` and
:mod:`.inertia`; the robots visadapt knows by name (:mod:`.catalog`)."""

from .robot import RobotModel, load_robot

__all__ = ["RobotModel", "load_robot"]
