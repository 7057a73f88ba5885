"""Adaptive kinematic scheme for velocity-commanded robots (eq. 39, Remark 2)."""

from __future__ import annotations

from .controller import Controller


class KinematicController(Controller):
    """The separation approach of Remark 2: joint-velocity command with adaptation.

    .. math::
        \\dot q_r = \\hat J^{*+} \\hat z(q) \\dot x_r,\\quad
        \\dot{\\hat a}_z = -\\Gamma_z Y_z^{*T}(q, \\dot q_r, x + x_d, \\dot x_r) \\Delta x,\\quad
        \\dot{\\hat a}_z^\\perp = \\Gamma_z^\\perp Y_z^{\\perp T}(q, \\dot q_r) \\Delta x     (eq. 39)

    The command is dq_r [rad/s], for a joint velocity servo (an ideal one gives s = 0).
    No dynamic model, no a_d.
    """

    name = "kinematic"
    command_kind = "velocity"
    uses_dynamics = False
    adapts_with_reference = True
