"""The paper's 8 dynamic parameters a_d as user coordinates of the dynamic regressor.

The paper (Sec. IV) gives a_d = [8.2688, 2.9925, 1.3538, 0.2578, 10.6250, 1.8050, 46.3050,
13.9650] for its 3-DOF elbow arm. In the reconstruction (shared/design/paper_3dof_model.md §6)

    M11 = a1 c2² + 2 a2 c2 c23 + a3 c23² + a4,  M22 = a5 + 2 a2 c3,  M23 = a6 + a2 c3,  M33 = a6,
    g   = [0, a7 c2 + a8 c23, a8 c23]

a1 = m2 lc2² + m3 l2², a2 = m3 l2 lc3, a3 = m3 lc3², a4 = I1, a5 = m2 lc2² + I2 + m3 (l2² +
lc3²) + I3, a6 = m3 lc3² + I3, a7 = (m2 lc2 + m3 l2) g, a8 = m3 lc3 g.

Here every a_i is one direction T[:, i] of the per-body parameters (π = T a, π₀ = 0), read
off the arm's joint/body structure: with joint axes z (joint frames), body k's parameters
about its joint origin enter as

* body 1 (turns about Z0 only): Izz1 in M11 -> a4;
* body 2 (pivots about the fixed point on Z0, rotation ω = q̇1 (s2, c2, 0) + q̇2 e_z in its
  frame): Iyy2 - Ixx2 multiplies c2² in M11 -> a1; Izz2 is M22 -> a5; gravity g·mx2 -> a7;
* body 3 (pivot at joint 3, offset l2 along x2): Iyy3 gives c23² in M11 -> a3; Izz3 gives
  M22 = M23 = M33 -> a6 (minus Izz2, to leave M22 to a5); l2·mx3 gives the c2 c23 and c3
  couplings -> a2; gravity g·mx3 -> a8.

a2 and a8 both come from mx3 (a2 = l2 a8 / g), so a2 lives in the inertial copy and a8 in the
gravity copy (``split_gravity=True``; see :mod:`visadapt.regressors.dynamic`). The true
coordinates of ``robots/paper_3dof/paper_3dof.urdf`` are [8.26875, 2.9925, 1.35375, 0.2578,
10.625, 1.805, 46.305, 13.965]; the paper rounds them to 4 decimals (:data:`PAPER_A_D`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ...errors import InvalidParameterization
from ...regressors.dynamic import DynamicRegressor
from ...regressors.inertial import PARAMETER_INDEX, pin_model

#: The paper's a_d (true plant parameters, rounded to 4 decimals by the paper).
PAPER_A_D = (8.2688, 2.9925, 1.3538, 0.2578, 10.6250, 1.8050, 46.3050, 13.9650)
#: The paper's initial estimate â_d(0) = [0_6, 30, 0].
PAPER_A_D_HAT0 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 30.0, 0.0)
PAPER_A_D_NAMES = tuple(f"a{i}" for i in range(1, 9))


def _structure(model: pin.Model) -> tuple[float, float]:
    """Check that ``model`` is the paper's elbow arm; return (l2, g)."""

    def fail(reason: str):
        raise InvalidParameterization(f"not the paper's 3-DOF elbow arm: {reason}")

    if model.njoints != 4 or model.nv != 3 or model.nq != 3:
        fail(f"expected 3 one-angle joints, got njoints={model.njoints - 1}, nv={model.nv}")
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    for j in (1, 2, 3):
        S = np.asarray(data.joints[j].S).reshape(6)
        if model.parents[j] != j - 1 or not np.allclose(S, [0, 0, 0, 0, 0, 1], atol=1e-12):
            fail(f"joint {model.names[j]} must be revolute about its frame's z, in a chain")
    gvec = np.asarray(model.gravity.linear)
    g = float(np.linalg.norm(gvec))
    z1 = data.oMi[1].rotation[:, 2]
    if g == 0 or abs(abs(z1 @ gvec) - g) > 1e-9 * g:
        fail("joint 1 axis must be parallel to gravity")
    P2, P3 = model.jointPlacements[2], model.jointPlacements[3]
    if (
        abs(P2.rotation[:, 2] @ [0.0, 0.0, 1.0]) > 1e-12
        or np.linalg.norm(P2.translation[:2]) > 1e-12
    ):
        fail("joint 2 axis must be perpendicular to joint 1 and meet its axis")
    l2 = float(P3.translation[0])
    if (not np.allclose(P3.rotation, np.eye(3), atol=1e-12)
            or np.linalg.norm(P3.translation[1:]) > 1e-12 or l2 <= 0):  # fmt: skip
        fail("joint 3 must be parallel to joint 2, at (l2, 0, 0) with l2 > 0 in joint 2's frame")
    return l2, g


def paper_coordinates(model) -> np.ndarray:
    """T ``(2 · 30, 8)`` of the paper's a_d on [π_inertial; π_gravity] (π₀ = 0)."""
    model = pin_model(model)
    l2, g = _structure(model)
    n10 = 10 * (model.njoints - 1)
    T = np.zeros((2 * n10, 8))

    def col(body: int, name: str, gravity: bool = False) -> int:
        return (n10 if gravity else 0) + 10 * (body - 1) + PARAMETER_INDEX[name]

    T[col(2, "Iyy"), 0] = 1.0  # a1
    T[col(3, "mx"), 1] = 1.0 / l2  # a2
    T[col(3, "Iyy"), 2] = 1.0  # a3
    T[col(1, "Izz"), 3] = 1.0  # a4
    T[col(2, "Izz"), 4] = 1.0  # a5
    T[col(3, "Izz"), 5] = 1.0  # a6 ...
    T[col(2, "Izz"), 5] = -1.0  # ... without M22's a5 part
    T[col(2, "mx", gravity=True), 6] = 1.0 / g  # a7
    T[col(3, "mx", gravity=True), 7] = 1.0 / g  # a8
    return T


def paper_dynamic_regressor(model, **kwargs) -> DynamicRegressor:
    """Dynamic regressor of the paper arm in the paper's coordinates a_d = [a1 … a8].

    ``model``: the ``paper_3dof`` Pinocchio model (or RobotModel), gravity 9.8 for the paper's
    numbers. Extra keyword arguments go to :class:`DynamicRegressor` (``n_samples``, ``seed``).

    Raises:
        InvalidParameterization: the model is not a 3-DOF elbow arm of that structure.
    """
    return DynamicRegressor(
        model,
        "user",
        T=paper_coordinates(model),
        names=PAPER_A_D_NAMES,
        split_gravity=True,
        **kwargs,
    )
