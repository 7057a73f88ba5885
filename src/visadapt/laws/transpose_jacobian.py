"""Adaptive transpose-Jacobian torque control (eqs. 35-38)."""

from __future__ import annotations

from .controller import Controller
from .torque import TRANSPOSE_JACOBIAN


class TransposeJacobianController(Controller):
    """Adaptive transpose-Jacobian control (Sec. III-C).

    .. math::
        \\tau = -\\hat J^{*T} K_1 \\hat J^* s + Y_d(q, \\dot q, \\dot q_r, \\ddot q_r) \\hat a_d   (eq. 35)

        \\dot{\\hat a}_d = -\\Gamma_d Y_d^T s                                            (eq. 36)

        \\dot{\\hat a}_z = -\\Gamma_z Y_z^{*T}(q, \\dot q, x + x_d, \\dot x_r) \\Delta x       (eq. 37)

        \\dot{\\hat a}_z^\\perp = \\Gamma_z^\\perp Y_z^{\\perp T}(q, \\dot q) \\Delta x           (eq. 38)

    The paper defines dq_r, s and ddq_r of (35)-(38) by reference to (22)-(24); the same
    definitions are used, with the estimate rates of (37)-(38) inside ddq_r. The kinematic
    regressors use the measured dq, not dq_r. In robust mode (n > 2N) the feedback adds
    ``-D s`` (:func:`visadapt.laws.torque.null_space_damping`), which keeps V1-dot <= 0.
    """

    name = "transpose-jacobian"
    command_kind = "torque"
    uses_dynamics = True
    adapts_with_reference = False
    torque_law = TRANSPOSE_JACOBIAN
