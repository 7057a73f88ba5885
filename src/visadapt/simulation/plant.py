"""The true plant: the arm the controller does not know.

* :class:`TorquePlant`: rigid-body dynamics of the TRUE model, ``ddq = aba(q, dq, tau)``
  (Pinocchio's articulated-body algorithm), with optional per-joint torque saturation.
* :class:`VelocityPlant`: a joint velocity servo for the kinematic scheme (eq. 39): ideal
  (``dq = command``) or a first-order lag ``T ddq + dq = command``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import InputError, ShapeError

__all__ = ["TorquePlant", "VelocityPlant", "default_torque_limits", "make_plant"]


def default_torque_limits(model: pin.Model) -> np.ndarray:
    """Per-joint torque limits [N m] from ``model.effortLimit``; ``inf`` where it is not finite
    or not positive (URDF files write ``effort="0"`` for "unspecified")."""
    lim = np.array(model.effortLimit, dtype=float).copy()
    lim[~np.isfinite(lim) | (lim <= 0)] = np.inf
    return lim


def _limits(model: pin.Model, torque_limits) -> np.ndarray:
    if torque_limits is None:
        return default_torque_limits(model)
    if torque_limits is False:
        return np.full(model.nv, np.inf)
    arr = np.asarray(torque_limits, dtype=float)
    if arr.ndim == 0:
        arr = np.full(model.nv, float(arr))
    if arr.shape != (model.nv,):
        raise ShapeError("torque_limits", (model.nv,), arr.shape)
    if np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise InputError(f"torque limits must be > 0 (inf: no limit), got {arr}")
    return arr.copy()


class TorquePlant:
    """Forward dynamics of the true arm with optional joint-torque saturation.

    Args:
        robot: the true :class:`~visadapt.robot.RobotModel` (its inertias are the truth).
        torque_limits: ``None``: ``model.effortLimit`` where finite and positive;
            ``False``: no saturation; a scalar or one value per joint [N m] (``inf``: none).
    """

    kind = "torque"

    def __init__(self, robot, torque_limits=None):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.limits = _limits(self.model, torque_limits)
        self.saturates = bool(np.any(np.isfinite(self.limits)))
        self._neg_limits = -self.limits

    def saturate(self, tau: np.ndarray) -> np.ndarray:
        """Applied torque: ``tau`` clipped to the limits [N m]."""
        if not self.saturates:
            return tau
        return np.minimum(np.maximum(tau, self._neg_limits), self.limits)

    def clipped(self, tau: np.ndarray) -> np.ndarray:
        """Per-joint mask of the torques that exceed their limits (array ``(..., nv)``)."""
        return np.abs(tau) > self.limits

    def acceleration(self, q, dq, tau) -> np.ndarray:
        """``ddq = M(q)^-1 (tau - C(q, dq) dq - g(q))`` of the true model [rad/s^2]."""
        return pin.aba(self.model, self.data, q, dq, tau)

    def describe(self) -> dict:
        """JSON-ready description for the run metadata: kind and torque limits [N m]
        (None where unlimited)."""
        lim = [None if not np.isfinite(v) else float(v) for v in self.limits]
        return {"kind": "torque", "torque_limits": lim}


class VelocityPlant:
    """Joint velocity servo: ``dq = command`` (ideal, ``time_constant = 0``) or the lag
    ``ddq = (command - dq) / T``.

    Args:
        robot: the true robot.
        time_constant: servo time constant T [s] (0: ideal servo).
    """

    kind = "velocity"

    def __init__(self, robot, time_constant: float = 0.0):
        T = float(time_constant)
        if not (np.isfinite(T) and T >= 0):
            raise InputError(f"servo time constant must be >= 0, got {time_constant!r}")
        self.robot = robot
        self.model = robot.model
        self.time_constant = T
        self.ideal = T == 0.0
        self.limits = np.full(self.model.nv, np.inf)
        self.saturates = False

    def acceleration(self, dq, command) -> np.ndarray:
        """``ddq = (command - dq) / T`` of the lagged servo [rad/s^2]."""
        return (command - dq) / self.time_constant

    def describe(self) -> dict:
        """JSON-ready description for the run metadata: kind and servo time constant [s]."""
        return {"kind": "velocity", "servo_time_constant_s": self.time_constant}


def make_plant(robot, command_kind: str, torque_limits=None, servo_time_constant: float = 0.0):
    """The plant matching a controller's ``command_kind`` ("torque" or "velocity"):
    ``torque_limits`` [N m] per joint for the torque plant, ``servo_time_constant`` [s] of
    the first-order joint-velocity servo (0: ideal) for the velocity plant."""
    if command_kind == "torque":
        return TorquePlant(robot, torque_limits)
    if command_kind == "velocity":
        return VelocityPlant(robot, servo_time_constant)
    raise InputError(f"controller command_kind must be 'torque' or 'velocity', got "
                     f"{command_kind!r}")
