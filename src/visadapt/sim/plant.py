"""The plant: the arm the controller drives but does not know.

:class:`Plant` is what the closed loop (:func:`visadapt.sim.simulate`) needs from an arm,
simulated or real: its measured state ``(q, dq)``, a command held until the next one
(:meth:`Plant.hold`, which applies the actuator limits) and the passing of time
(:meth:`Plant.advance`). :class:`SimulatedPlant` adds the continuous-time model
(:meth:`SimulatedPlant.acceleration`) that the ``"continuous"`` mode integrates together with
the controller's estimates. The Pinocchio plants:

* :class:`TorquePlant`: rigid-body dynamics of the TRUE model, ``ddq = aba(q, dq, tau)``
  (Pinocchio's articulated-body algorithm), with optional per-joint torque saturation.
* :class:`VelocityPlant`: a joint velocity servo for the kinematic scheme (eq. 39): ideal
  (``dq = command``) or a first-order lag ``T ddq + dq = command``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np
import pinocchio as pin

from ..errors import InputError, InvalidTiming, ShapeError
from .integrators import HeldTorqueRK4, is_vector_space, rk4_step

__all__ = ["Plant", "SimulatedPlant", "TorquePlant", "VelocityPlant", "default_torque_limits",
           "identify_servo_lag", "make_plant"]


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


class Plant(ABC):
    """An arm driven by a held command: what the closed loop needs from a simulated or real arm.

    Attributes:
        kind: ``"torque"`` (commands in N m) or ``"velocity"`` (commands in rad/s); it must
            match the controller's ``command_kind``.
        model: the Pinocchio model of the configuration ``q`` (for nq, nv and joint limits).
        limits: per-joint command limits (N m for torque, ``inf``: none), shape (nv,).
        saturates: whether any limit is finite.
        q: the configuration (nq,) [rad] after :meth:`reset` / :meth:`advance` (what the
            controller is given as measured).
        dq: the joint velocity (nv,) [rad/s], likewise.

    A real arm implements :meth:`advance` as "wait for the next control tick and read the
    encoders"; the loop calls, per control instant: ``q``, ``dq``, then :meth:`hold`, then
    (except at the last instant) :meth:`advance` with the control period.
    """

    kind: str
    model: pin.Model
    limits: np.ndarray
    saturates: bool = False

    def reset(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Place the arm at configuration ``q`` (nq,) [rad] with joint velocity ``dq`` (nv,)
        [rad/s] (a simulated plant; a real one would check it is there)."""
        self.q = q
        self.dq = dq

    @abstractmethod
    def hold(self, command: np.ndarray) -> np.ndarray:
        """Hold ``command`` (nv,) until the next call (zero-order hold); return the command
        actually applied (after saturation), in the command's unit."""

    @abstractmethod
    def advance(self, period: float) -> None:
        """Let ``period`` [s] pass under the held command; ``q`` and ``dq`` become the
        state at the end of it."""

    def clipped(self, commands: np.ndarray) -> np.ndarray:
        """Mask of the commands beyond the limits (array ``(..., nv)`` of bool)."""
        return np.abs(commands) > self.limits

    @abstractmethod
    def describe(self) -> dict:
        """JSON-ready description (recorded in the result's metadata)."""


class SimulatedPlant(Plant):
    """A plant with a continuous-time model, integrated by fixed-step RK4.

    Attributes:
        step: RK4 step used by :meth:`advance` [s].
        velocity_is_state: whether ``dq`` is a state of the model (``dq`` then evolves by
            :meth:`acceleration`); if not (the ideal velocity servo) ``dq`` is the command.
    """

    velocity_is_state: bool = True

    def __init__(self, robot, integrator_step: float):
        step = float(integrator_step)
        if not (np.isfinite(step) and step > 0):
            raise InvalidTiming(f"integrator_step must be a positive finite number of seconds, "
                                f"got {integrator_step!r}")
        self.robot = robot
        self.model = robot.model
        self.step = step
        self._period = None
        self._substeps = 0

    def substeps(self, period: float) -> int:
        """Number of RK4 steps in ``period`` [s] (an integer multiple of :attr:`step`)."""
        if period != self._period:
            ratio = period / self.step
            n = int(round(ratio))
            if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
                raise InvalidTiming(f"period {period} s must be an integer multiple of the "
                                    f"plant's integrator step {self.step} s")
            self._period, self._substeps = period, n
        return self._substeps

    @abstractmethod
    def acceleration(self, q: np.ndarray, dq: np.ndarray, command: np.ndarray) -> np.ndarray:
        """Joint acceleration (nv,) [rad/s^2] at state (q, dq) under ``command`` (saturated
        here as :meth:`hold` would)."""


class TorquePlant(SimulatedPlant):
    """Forward dynamics of the true arm with optional joint-torque saturation.

    Args:
        robot: the true :class:`~visadapt.model.robot.RobotModel` (its inertias are the truth).
        torque_limits: ``None``: ``model.effortLimit`` where finite and positive;
            ``False``: no saturation; a scalar or one value per joint [N m] (``inf``: none).
        integrator_step: RK4 step [s] of :meth:`advance`.
    """

    kind = "torque"

    def __init__(self, robot, torque_limits=None, integrator_step: float = 0.001):
        super().__init__(robot, integrator_step)
        self.data = robot.model.createData()
        self.limits = _limits(self.model, torque_limits)
        self.saturates = bool(np.any(np.isfinite(self.limits)))
        self._neg_limits = -self.limits
        self._vector_space = is_vector_space(self.model)
        self._rk4 = HeldTorqueRK4(self.model, self.data, self._vector_space)
        self._held = np.zeros(self.model.nv)

    @property
    def held(self) -> np.ndarray:
        """The torque held since the latest :meth:`hold` (saturated) [N m], (nv,)."""
        return self._held

    @property
    def vector_space(self) -> bool:
        """Whether the configuration is a vector space (the compiled RK4 applies)."""
        return self._vector_space

    def saturate(self, tau: np.ndarray) -> np.ndarray:
        """Applied torque: ``tau`` clipped to the limits [N m]."""
        if not self.saturates:
            return tau
        return np.minimum(np.maximum(tau, self._neg_limits), self.limits)

    def hold(self, command: np.ndarray) -> np.ndarray:
        """Hold the saturated torque [N m]; return it."""
        self._held = self.saturate(command)
        return self._held

    def advance(self, period: float) -> None:
        """RK4 of the rigid-body dynamics under the held torque over ``period`` [s], :attr:`step`
        by step."""
        self.q, self.dq = self._rk4(self.q, self.dq, self._held, self.step,
                                    self.substeps(period))

    def acceleration(self, q, dq, command) -> np.ndarray:
        """``ddq = M(q)^-1 (tau - C(q, dq) dq - g(q))`` of the true model, ``tau`` the
        saturated ``command`` [rad/s^2]."""
        return pin.aba(self.model, self.data, q, dq, self.saturate(command))

    def describe(self) -> dict:
        """JSON-ready description for the run metadata: kind and torque limits [N m]
        (None where unlimited)."""
        lim = [None if not np.isfinite(v) else float(v) for v in self.limits]
        return {"kind": "torque", "torque_limits": lim}


class VelocityPlant(SimulatedPlant):
    """Joint velocity servo: ``dq = command`` (ideal, ``time_constant = 0``) or the lag
    ``ddq = (command - dq) / T``.

    The lag is the response of a position-controlled arm's drive on the arm's own rigid-body
    model (the MuJoCo plant's :mod:`~visadapt.sim.lagged_drive`: the command lagged by T into
    a reference tracked by a computed-torque loop). This plant has no damping or friction for
    that loop to reject, so the loop's response is the lag itself and it is not simulated.

    Args:
        robot: the true robot.
        time_constant: servo time constant T [s] (0: ideal servo).
        integrator_step: RK4 step [s] of the lagged servo; at most T.
    """

    kind = "velocity"

    def __init__(self, robot, time_constant: float = 0.0, integrator_step: float = 0.001):
        T = float(time_constant)
        if not (np.isfinite(T) and T >= 0):
            raise InputError(f"servo time constant must be >= 0, got {time_constant!r}")
        super().__init__(robot, integrator_step)
        if T > 0 and self.step > T:
            raise InvalidTiming(f"integrator_step {self.step} s must not exceed the servo time "
                                f"constant {T} s (use a step of T/5 or smaller)")
        self.time_constant = T
        self.ideal = T == 0.0
        self.velocity_is_state = not self.ideal
        self.limits = np.full(self.model.nv, np.inf)
        self.saturates = False
        self._held = np.zeros(self.model.nv)

    def hold(self, command: np.ndarray) -> np.ndarray:
        """Hold the velocity command [rad/s] (never clipped); return it."""
        self._held = command
        return command

    def advance(self, period: float) -> None:
        """Over ``period`` [s]: ideal servo: ``q += period * command`` on the manifold,
        ``dq = command``; lagged servo: RK4 of the lag, :attr:`step` by step."""
        cmd = self._held
        if self.ideal:
            self.q = pin.integrate(self.model, self.q, period * cmd)
            self.dq = cmd.copy()
            return
        T_lag = self.time_constant

        def lag(_t, _q, y):
            return y, (cmd - y) / T_lag

        q, v, h = self.q, self.dq, self.step
        for i in range(self.substeps(period)):
            q, v = rk4_step(self.model, lag, i * h, q, v, h)
        self.q, self.dq = q, v

    def clipped(self, commands: np.ndarray) -> np.ndarray:
        """Never clipped: all False."""
        return np.zeros(np.shape(commands), dtype=bool)

    def acceleration(self, q, dq, command) -> np.ndarray:
        """``ddq = (command - dq) / T`` of the lagged servo [rad/s^2]."""
        return (command - dq) / self.time_constant

    def describe(self) -> dict:
        """JSON-ready description for the run metadata: kind and servo time constant [s]."""
        return {"kind": "velocity", "servo_time_constant_s": self.time_constant}


def make_plant(robot, command_kind: str, torque_limits=None, servo_time_constant: float = 0.0,
               integrator_step: float = 0.001) -> SimulatedPlant:
    """The Pinocchio plant matching a controller's ``command_kind`` ("torque" or "velocity"),
    integrated by RK4 at ``integrator_step`` [s]: ``torque_limits`` [N m] per joint for the
    torque plant, ``servo_time_constant`` [s] of the first-order joint-velocity servo (0:
    ideal) for the velocity plant."""
    if command_kind == "torque":
        return TorquePlant(robot, torque_limits, integrator_step)
    if command_kind == "velocity":
        return VelocityPlant(robot, servo_time_constant, integrator_step)
    raise InputError(f"controller command_kind must be 'torque' or 'velocity', got "
                     f"{command_kind!r}")


def identify_servo_lag(commands, velocities, period: float) -> float:
    """The time constant T [s] of a first-order joint velocity servo, from a log: the command
    ``commands[k]`` (K, n) [rad/s] held over ``[t_k, t_k + period]`` and the measured joint
    velocities ``velocities[k]`` (K + 1, n) [rad/s] at ``t_k`` (a step response, or any run).

    The lag ``T ddq + dq = u`` under a held u is exactly ``v_{k+1} - u_k = a (v_k - u_k)``,
    ``a = exp(-period / T)``; ``a`` is the least-squares fit over every joint and instant
    (pooled: the law takes one T). Measurement noise biases it towards 0 (a shorter T), by
    the noise's share of ``|v_k - u_k|^2``: excite with steps well above the noise.

    Raises:
        ShapeError: the arrays' shapes; InputError: non-finite values, no excitation (``v = u``
        throughout) or a fit that is no first-order lag (``a`` outside (0, 1)).
    """
    h = float(period)
    if not (math.isfinite(h) and h > 0):
        raise InvalidTiming(f"period must be a positive finite number of seconds, got {period!r}")
    u, v = np.asarray(commands, dtype=float), np.asarray(velocities, dtype=float)
    if u.ndim != 2 or v.shape != (u.shape[0] + 1, u.shape[1]):
        raise ShapeError("velocities", ("K + 1", "n") if u.ndim == 2 else ("K", "n"),
                         v.shape if u.ndim == 2 else u.shape)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(v))):
        raise InputError("servo identification: the commands and velocities must be finite")
    before, after = v[:-1] - u, v[1:] - u
    energy = float(np.sum(before * before))
    if not energy > 0.0:
        raise InputError("servo identification: the velocities never differ from the commands "
                         "(no excitation: log a step of the command)")
    a = float(np.sum(after * before)) / energy
    if not 0.0 < a < 1.0:
        raise InputError(f"servo identification: the log is no first-order lag (fitted decay "
                         f"per period {a:.4g}, valid: in (0, 1))")
    return -h / math.log(a)
