"""A driver's joints to the model's configuration, and commands back.

A robot driver reports joint positions and velocities by name, in its own order, one angle
per joint [rad] (and possibly joints the model does not have, such as gripper fingers that
the model locks). Pinocchio's reduced model wants ``q`` (nq,) in its own joint order, with
each continuous (unbounded revolute) joint stored as the pair ``(cos θ, sin θ)``, and
``dq`` (nv,). :class:`JointMap` does that conversion and sends commands back in the driver's
order.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import InputError, JointNotFound, NonFiniteInput, ShapeError
from ..runtime.guard import Abort

__all__ = ["JointMap", "check_state", "measured_configuration", "measured_velocity"]

_F64 = np.dtype(float)


def check_state(servo, t: float, q, dq) -> None:
    """The measured state of a :class:`~visadapt.servo.ServoLoop`'s tick at ``t`` [s]
    checked: a non-finite ``q`` [rad] or ``dq`` [rad/s] (NonFiniteInput), or the guard's state
    check (joint speed within bound, finite estimates) as a Diverged (the loop's abort)."""
    if not math.isfinite(q.dot(q)):
        raise NonFiniteInput("q")
    if not math.isfinite(dq.dot(dq)):
        raise NonFiniteInput("dq")
    try:
        servo.guard.state(q, dq, servo.state.estimates)
    except Abort as ab:
        servo._abort(t, ab.reason)


def measured_configuration(robot, joints, q) -> np.ndarray:
    """The model configuration (nq,) of a measured ``q``: driver angles through ``joints``
    (a :class:`JointMap`), else the configuration itself, or one angle per DOF (nv,) when
    nq != nv.

    Raises:
        ShapeError, NonFiniteInput."""
    if joints is not None:
        return joints.configuration(q)
    model = robot.model
    a = np.asarray(q, dtype=float)
    if a.shape == (model.nq,):
        out = a  # used within the call only (the log copies it)
    elif model.nq != model.nv and a.shape == (model.nv,):
        out = robot.configuration(a)
    else:
        raise ShapeError("q", (model.nq,), a.shape)
    if not math.isfinite(out.dot(out)):
        raise NonFiniteInput("q")
    return out


def measured_velocity(robot, joints, dq) -> np.ndarray:
    """The model's ``dq`` (nv,) [rad/s] of a measured joint velocity (through ``joints``).

    Raises:
        ShapeError, NonFiniteInput."""
    if joints is not None:
        out = joints.velocity(dq)
    elif type(dq) is np.ndarray and dq.dtype == _F64 and dq.shape == (robot.nv,):
        out = dq
    else:
        out = np.asarray(dq, dtype=float)
        if out.shape != (robot.nv,):
            raise ShapeError("dq", (robot.nv,), out.shape)
    if not math.isfinite(out.dot(out)):
        raise NonFiniteInput("dq")
    return out


class JointMap:
    """Map between a driver's named joints and the model's ``q`` / ``dq``.

    Args:
        robot: the :class:`~visadapt.model.robot.RobotModel`.
        names: the driver's joint names, in the order of its arrays. Every joint of the model
            must appear; names the model does not have (locked joints, fingers) are skipped.

    Raises:
        InputError: a model joint missing from ``names``, or a duplicate name.
    """

    def __init__(self, robot, names: Sequence[str]):
        names = [str(n) for n in names]
        if len(set(names)) != len(names):
            raise InputError(f"duplicate joint names in the driver's list: {names}")
        model = robot.model
        self.names = tuple(names)
        self.model_names = tuple(model.names[1:])
        missing = [n for n in self.model_names if n not in names]
        if missing:
            err = JointNotFound(missing[0], names)
            err.args = (f"the model's joint {missing[0]!r} is not among the driver's joints "
                        f"{list(names)} (the model's: {list(self.model_names)}; give the "
                        "driver's names for every model joint)",)
            raise err
        self.n_driver = len(names)
        self.nq, self.nv = model.nq, model.nv
        # per model joint: index in the driver's arrays, q index, v index, continuous?
        self._driver_index = np.empty(self.nv, dtype=int)
        cont_q, cont_v, plain_q, plain_v = [], [], [], []
        for j in range(1, model.njoints):
            jm = model.joints[j]
            if jm.nv != 1:
                raise InputError(f"joint '{model.names[j]}' has {jm.nv} DOF; a JointMap maps "
                                 f"1-DOF joints only")
            d = names.index(model.names[j])
            self._driver_index[jm.idx_v] = d
            if jm.nq == 2:
                cont_q.append(jm.idx_q)
                cont_v.append(jm.idx_v)
            else:
                plain_q.append(jm.idx_q)
                plain_v.append(jm.idx_v)
        self._cont_q, self._cont_v = np.array(cont_q, int), np.array(cont_v, int)
        self._plain_q, self._plain_v = np.array(plain_q, int), np.array(plain_v, int)
        self.extra = tuple(n for n in names if n not in self.model_names)
        # without continuous joints q is one gather of the driver's positions; a driver with
        # exactly the model's joints gets a command by one gather of the model's (per tick)
        self._q_index = None
        if not cont_q:
            self._q_index = np.empty(self.nq, dtype=int)
            self._q_index[self._plain_q] = self._driver_index[self._plain_v]
        self._to_index = None
        if self.n_driver == self.nv:
            self._to_index = np.empty(self.nv, dtype=int)
            self._to_index[self._driver_index] = np.arange(self.nv)
        self._shape = (self.n_driver,)

    def fast_indices(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """``(gather, order)``: ``q = positions[gather]`` and ``dq = velocities[gather]``
        for the driver's float arrays (None: a continuous joint; ``slice(None)``: the driver
        lists the model's joints in its order, nothing else), ``command[order]`` in the
        driver's order (None: the driver has joints the model lacks)."""
        gather = self._q_index
        if gather is not None and not np.array_equal(gather, self._driver_index):
            gather = None
        elif gather is not None and np.array_equal(gather, np.arange(self.n_driver)):
            gather = slice(None)  # (the model's own order: a view, no copy)
        return gather, self._to_index

    def _driver(self, values, what: str) -> np.ndarray:
        a = values if type(values) is np.ndarray and values.dtype is _F64 else \
            np.asarray(values, dtype=float)
        if a.shape != self._shape:
            raise ShapeError(f"driver {what}", (self.n_driver,), a.shape)
        return a

    def angles(self, positions) -> np.ndarray:
        """One angle per model DOF (nv,) [rad] from the driver's positions."""
        return self._driver(positions, "positions")[self._driver_index]

    def configuration(self, positions) -> np.ndarray:
        """The model configuration ``q`` (nq,) from the driver's positions [rad]
        (continuous joints as ``(cos θ, sin θ)``)."""
        if self._q_index is not None:  # (no continuous joint: one gather, a new array)
            return self._driver(positions, "positions")[self._q_index]
        theta = self.angles(positions)
        q = np.empty(self.nq)
        q[self._plain_q] = theta[self._plain_v]
        th = theta[self._cont_v]
        q[self._cont_q] = np.cos(th)
        q[self._cont_q + 1] = np.sin(th)
        return q

    def velocity(self, velocities) -> np.ndarray:
        """``dq`` (nv,) [rad/s] from the driver's joint velocities."""
        return self._driver(velocities, "velocities")[self._driver_index]

    def to_driver(self, command, fill: float = 0.0) -> np.ndarray:
        """A model-ordered command (nv,) [N m or rad/s] in the driver's order (``fill`` for
        the driver's joints the model does not have)."""
        c = np.asarray(command, dtype=float)
        if c.shape != (self.nv,):
            raise ShapeError("command", (self.nv,), c.shape)
        if self._to_index is not None:  # (no extra joint: ``fill`` is not used)
            return c[self._to_index]
        out = np.full(self.n_driver, float(fill))
        out[self._driver_index] = c
        return out

    def from_configuration(self, q) -> np.ndarray:
        """The driver's positions [rad] of a model configuration ``q`` (nq,) (the inverse of
        :meth:`configuration`; the driver's extra joints get 0)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise ShapeError("q", (self.nq,), q.shape)
        theta = np.empty(self.nv)
        theta[self._plain_v] = q[self._plain_q]
        theta[self._cont_v] = np.arctan2(q[self._cont_q + 1], q[self._cont_q])
        return self.to_driver(theta)
