"""Adaptive inverse-Jacobian-like torque control (eqs. 22-31)."""

from __future__ import annotations

from .controller import Controller
from .torque import INVERSE_JACOBIAN


class InverseJacobianController(Controller):
    """Adaptive inverse-Jacobian-like control (Sec. III-B, Theorem 1).

    .. math::
        \\tau = -K s + Y_d(q, \\dot q, \\dot q_r, \\ddot q_r) \\hat a_d                 (eq. 28)

        \\dot{\\hat a}_d = -\\Gamma_d Y_d^T s                                          (eq. 29)

        \\dot{\\hat a}_z = -\\Gamma_z Y_z^{*T}(q, \\dot q_r, x + x_d, \\dot x_r) \\Delta x   (eq. 30)

        \\dot{\\hat a}_z^\\perp = \\Gamma_z^\\perp Y_z^{\\perp T}(q, \\dot q_r) \\Delta x       (eq. 31)

    with s = dq - dq_r (eq. 24) and dq_r, ddq_r from eqs. 22-23 (written once, in
    :mod:`visadapt.laws.law`). The depth estimate is never inverted.
    """

    name = "inverse-jacobian"
    command_kind = "torque"
    uses_dynamics = True
    adapts_with_reference = True
    torque_law = INVERSE_JACOBIAN
