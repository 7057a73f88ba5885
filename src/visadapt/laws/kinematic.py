"""Adaptive kinematic scheme for velocity-commanded robots (eq. 39, Remark 2), and its lead
for a lagging joint velocity servo.

Remark 2 assumes the servo makes ``s = dq - dq_r`` square integrable and bounded. A
position-controlled arm executing velocity commands is, to first order, the lag
``T ddq + dq = u`` (T [s] its time constant): with ``u = dq_r`` it gives
``T ds/dt + s = -T ddq_r``, and s follows ``-T ddq_r`` filtered, which is not square
integrable while the reference moves (a tracked trajectory). The lead (robust mode,
``servo_time_constant = T > 0``) commands

.. math::
    u = \\dot q_r + T \\ddot q_r

with ``ddq_r`` eq. 23 (the reference's exact rate, with the running estimate rates), so that
``T ds/dt + s = 0``: ``s(t) = s(0) exp(-t / T)``, square integrable and bounded, which is
Remark 2's assumption itself; eq. 39's adaptation, eq. 27 and V2 (eq. 33, with
``l_M <= sup|J*|^2 |s(0)|^2 T / (2 min z)``) are unchanged. Added assumptions: the servo is
first order with the declared T (a wrong one, T_true, leaves ``T_true ds/dt + s =
(T - T_true) ddq_r``: the lag's effect scaled by ``|T - T_true| / T_true``), ``ddq_r`` is
bounded (it is under Theorem 1's conditions: full row rank of J*^) and the control period h
is well below T (the zero-order hold of the lead leaves a relative mismatch of about
``h / (2 T)``). ``T = 0`` is eq. 39 exactly (bit for bit); paper mode keeps it.
"""

from __future__ import annotations

import math

from ..errors import InvalidGain, InvalidTiming
from .controller import Controller

__all__ = ["KinematicController", "check_servo_time_constant"]


def _time_constant(value) -> float:
    """``value`` as a servo time constant [s]: a finite number >= 0 (else :class:`InvalidGain`)."""
    try:
        T = float(value)
    except (TypeError, ValueError):
        raise InvalidGain("servo_time_constant", f"must be a number of seconds >= 0, got {value!r}") from None
    if isinstance(value, bool) or not (math.isfinite(T) and T >= 0.0):
        raise InvalidGain("servo_time_constant", f"must be a finite number of seconds >= 0 "
                                                 f"(0: an ideal servo), got {value!r}")
    return T


def check_servo_time_constant(value, control_period: float) -> float:
    """The declared servo time constant [s] for a loop at ``control_period`` [s]: a finite
    number >= 0 (:class:`InvalidGain`), either 0 (an ideal servo) or at least the control
    period (:class:`InvalidTiming`: a servo that settles within one period is ideal at this
    rate, and the lead's zero-order hold is meaningful only for h well below T)."""
    T = _time_constant(value)
    if 0.0 < T < control_period:
        raise InvalidTiming(f"servo time constant {T:g} s is below the control period "
                            f"{control_period:g} s: such a servo is ideal at this rate (declare 0) "
                            f"or declare T >= {control_period:g} s")
    return T


class KinematicController(Controller):
    """The separation approach of Remark 2: joint-velocity command with adaptation.

    .. math::
        \\dot q_r = \\hat J^{*+} \\hat z(q) \\dot x_r,\\quad
        \\dot{\\hat a}_z = -\\Gamma_z Y_z^{*T}(q, \\dot q_r, x + x_d, \\dot x_r) \\Delta x,\\quad
        \\dot{\\hat a}_z^\\perp = \\Gamma_z^\\perp Y_z^{\\perp T}(q, \\dot q_r) \\Delta x     (eq. 39)

    The command is dq_r [rad/s] for a joint velocity servo (an ideal one gives s = 0), or,
    with ``servo_time_constant = T > 0`` (robust mode), ``dq_r + T ddq_r`` (eq. 23), which
    cancels a first-order servo lag of time constant T (module docstring). No dynamic model,
    no a_d.

    Args:
        servo_time_constant: the servo's declared (or identified,
            :func:`visadapt.sim.plant.identify_servo_lag`) time constant T [s]; 0: ideal.
        *args, **kwargs: :class:`~visadapt.laws.controller.Controller`'s.

    Raises:
        InvalidGain: T negative, not finite or not a number, or T > 0 in paper mode.
    """

    name = "kinematic"
    command_kind = "velocity"
    uses_dynamics = False
    adapts_with_reference = True

    def __init__(self, *args, servo_time_constant: float = 0.0, **kwargs):
        T = _time_constant(servo_time_constant)
        if T > 0.0 and kwargs.get("robust") is None:
            raise InvalidGain("servo_time_constant", "the servo lead is a robust-mode measure "
                              "(paper mode runs eq. 39 exactly): use robust mode or declare 0")
        self.servo_time_constant = T
        super().__init__(*args, **kwargs)
