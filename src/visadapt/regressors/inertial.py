"""Inertial parameters of a Pinocchio model: the 10 per body, their names, and the
preference order of the base-parameter search (:mod:`visadapt.regressors.dynamic`)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import InputError, UnsupportedJoint, UnsupportedRobot

#: Names of the 10 per-body parameters, in ``Inertia.toDynamicParameters()`` order.
PARAMETER_NAMES = ("m", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
#: Index of each name in :data:`PARAMETER_NAMES`.
PARAMETER_INDEX = {n: i for i, n in enumerate(PARAMETER_NAMES)}
_AXES = "xyz"


class MultiDofJoint(UnsupportedJoint):
    """A joint with several DOF (spherical, free-flyer, planar, ...): not supported here.

    Their velocities are quasi-velocities (not time derivatives of coordinates), and then the
    polarisation C(q, v) w = ¼ [h(v + w) − h(v − w)] is not a Coriolis matrix with Ṁ − 2C skew.
    """

    def __init__(self, joint: str, joint_type: str, nv: int):
        self.joint = joint
        self.joint_type = joint_type
        self.nv = int(nv)
        UnsupportedRobot.__init__(
            self,
            f"joint '{joint}' ({joint_type}) has {nv} DOF; the dynamic regressor needs 1-DOF "
            "joints (revolute, continuous or prismatic)",
        )


def pin_model(model) -> pin.Model:
    """The ``pinocchio.Model`` of a visadapt :class:`~visadapt.model.RobotModel` or of a model.

    Raises:
        InputError: neither.
    """
    inner = getattr(model, "model", model)  # RobotModel or pin.Model
    if not isinstance(inner, pin.Model):
        raise InputError(
            f"expected a pinocchio.Model or a visadapt RobotModel, got {type(model).__name__}"
        )
    return inner


def body_names(model) -> tuple[str, ...]:
    """Name of the body carried by every joint (its first BODY frame; else the joint name)."""
    model = pin_model(model)
    names = list(model.names[1:])
    found = [False] * len(names)
    for f in model.frames:
        j = int(f.parentJoint)
        if f.type == pin.FrameType.BODY and j > 0 and not found[j - 1]:
            names[j - 1] = f.name
            found[j - 1] = True
    return tuple(names)


def dynamic_parameters(model) -> np.ndarray:
    """The model's full parameter vector π (10 per body, ``toDynamicParameters`` order)."""
    model = pin_model(model)
    return np.concatenate(
        [np.asarray(model.inertias[j].toDynamicParameters()) for j in range(1, model.njoints)]
    )


def slotine_li_reference(model, data, q, dq, zeta, dzeta) -> np.ndarray:
    """Three-call form of architecture.md §4 (full coordinates); a reference for tests."""
    z = np.zeros(model.nv)
    Y = pin.computeJointTorqueRegressor(model, data, q, z, dzeta).copy()
    Y += 0.25 * pin.computeJointTorqueRegressor(model, data, q, dq + zeta, z)
    Y -= 0.25 * pin.computeJointTorqueRegressor(model, data, q, dq - zeta, z)
    return Y


def _preference_order(model: pin.Model) -> np.ndarray:
    """Column order for the base-parameter search (see the module docstring)."""
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    order = []
    for j in range(1, model.njoints):
        k = 2  # default: treat z as the axis
        if model.joints[j].nv == 1:
            S = np.asarray(data.joints[j].S).reshape(6)
            w = S[3:]
            if np.linalg.norm(S[:3]) < 1e-12 and np.linalg.norm(w) > 0:
                big = int(np.argmax(np.abs(w)))
                if np.linalg.norm(np.delete(w, big)) < 1e-9 * np.abs(w[big]):
                    k = big
        a = _AXES[k]
        o1, o2 = (c for c in _AXES if c != a)
        prods = sorted(("I" + "".join(sorted(a + o)) for o in (o1, o2)), key=PARAMETER_NAMES.index)
        local = [
            f"I{a}{a}", f"I{o1}{o1}", f"I{o2}{o2}", *prods, "I" + o1 + o2,
            f"m{o1}", f"m{o2}", f"m{a}", "m",
        ]  # fmt: skip
        base = 10 * (j - 1)
        order += [base + PARAMETER_INDEX[n] for n in local]
    return np.asarray(order, dtype=int)


#: power of length in the unit of each of :data:`PARAMETER_NAMES` (kg, kg m, kg m^2)
_LENGTH_POWER = np.array([0, 1, 1, 1, 2, 2, 2, 2, 2, 2])


def arm_size(model) -> tuple[float, float]:
    """``(M, L)``: the model's total mass [kg] and a length [m] that bounds how far any of
    its mass lies from any joint origin: the summed joint offsets plus the largest body's
    root-mean-square distance of its mass from its own joint origin,
    ``sqrt(|c|^2 + tr(I_c) / (2 m))``."""
    model = pin_model(model)
    M = float(sum(model.inertias[j].mass for j in range(1, model.njoints)))
    chain = float(sum(np.linalg.norm(model.jointPlacements[j].translation)
                      for j in range(1, model.njoints)))
    spread = 0.0
    for j in range(1, model.njoints):
        Y = model.inertias[j]
        if Y.mass > 0:
            c = np.asarray(Y.lever)
            spread = max(spread, float(np.sqrt(c @ c + np.trace(Y.inertia) / (2.0 * Y.mass))))
    return M, chain + spread


def physical_bounds(model, mass_margin: float = 1.0) -> np.ndarray:
    """Bound on ``|pi_i|`` (10 per body, :data:`PARAMETER_NAMES` order) for every arm of this
    kinematic structure with total mass at most ``mass_margin`` x the model's, its mass at
    most L from each joint origin (:func:`arm_size`): ``|m| <= M``, ``|m c_a| <= M L``,
    ``|I_ab| <= M L^2`` (about the joint origin, ``|I_ab| <= int |r|^2 dm``)."""
    M, L = arm_size(model)
    M *= float(mass_margin)
    nb = pin_model(model).njoints - 1
    return np.tile(M * L ** _LENGTH_POWER.astype(float), nb)
