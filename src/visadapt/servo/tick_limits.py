"""The servo tick's output checks and limits in one compiled call: the loop's fast path.

After the law's step, :meth:`~visadapt.servo.ServoLoop.update` runs the output guard
(finite command and rates, image error within bound: :meth:`Guard.output
<visadapt.runtime.guard.Guard.output>`), clips the command to the command limits and, with a
driver, runs the supervisor's stop checks and its torque-rate or braking limit
(:mod:`~.supervisor`). Done with numpy these are a few dozen calls on arrays of one value per
joint.
:func:`limit_tick` does the common case in one compiled call: every check passed clearly, so
the loop only applies the clip and the torque-rate limit; it gives up (returns -1) whenever a
check fails or is within rounding of its bound, and the loop then runs the original checks,
which decide exactly (the stop, its reason, the exception). Either way the command sent is
the same: clipping is ``min``/``max`` (no rounding), and the fast path only takes cases whose
every decision it shares with the exact route.

It adds nothing to the law: Theorem 1's proof (``V_dot <= 0``) is the supervisor's to keep or
leave, as in :mod:`~.supervisor`.
"""

from __future__ import annotations

import math

import numpy as np

from .._numerics.jit import compiled, kernel, resolve
from .supervisor import SupervisorState

__all__ = ["TickLimits", "limit_tick", "state_within", "warm_tick"]

#: a test this close to its bound [rad, px^2 relative] leaves the fast path (rounding of the
#: compiled sums and fused multiply-adds against numpy's)
_SLACK = 1e-9

#: the supervisor's rows in ``consts``: centre, half width [rad] of the allowed positions,
#: 1 / (2 a_brake) [s^2/rad], the speed limit with its tolerance [rad/s]
CENTRE, HALF, INV_2BRAKE, VMAX = range(4)

#: ``mode``: no supervisor; the torque-rate limit; a velocity command (braking distances);
#: a torque command without a rate limit
PLAIN, RATED, VELOCITY, TORQUE = range(4)


@kernel
def limit_tick(cmd, rates, x, x_d, max_err2, limits, q, dq, last, consts, step, mode, out,
               clipped):
    """The common case of a tick's checks and limits (module docstring).

    Args:
        cmd (nv,), rates: the law's command [N m or rad/s] and estimate rates; x, x_d (2N,):
            the point the law stepped on and its reference [px]; max_err2: the largest
            ``|x - x_d|^2`` [px^2]; limits (nv,): the command limits (``inf``: none).
        q [rad], dq [rad/s] (nv,): the measured state; last (nv,): the command sent last;
        consts (4, nv): the supervisor's rows (:data:`CENTRE` ...); step: the largest
        torque change this tick [N m]; mode: :data:`PLAIN` ... :data:`TORQUE`.
        out (nv,): the command to send (written); clipped (nv,) bool: ``out != cmd``.

    Returns:
        -1: the exact checks must decide (a check fails or is within rounding of its bound);
        else bit 1: the command limits clipped it; bit 2: the supervisor limited it.
    """
    n = cmd.shape[0]
    s = 0.0
    for i in range(n):
        s += cmd[i] * cmd[i]
    for i in range(rates.shape[0]):
        s += rates[i] * rates[i]
    e2 = 0.0
    for i in range(x.shape[0]):
        d = x[i] - x_d[i]
        e2 += d * d
    if not (s < math.inf and e2 <= max_err2 * (1.0 - _SLACK)):
        return -1
    code = 0
    for i in range(n):
        c = min(max(cmd[i], -limits[i]), limits[i])
        if c != cmd[i]:
            code = 1
        out[i] = c
    if mode != PLAIN:
        for i in range(n):  # the stop checks: braking position inside the margin, speed
            a = abs(dq[i])
            p = abs(dq[i] * a * consts[INV_2BRAKE, i] + q[i] - consts[CENTRE, i]) - consts[HALF, i]
            if not (p <= -_SLACK and a - consts[VMAX, i] <= 0.0):
                return -1
    limited = False
    if mode == VELOCITY:  # a speed that cannot brake within the margin: the exact route
        for i in range(n):
            near = abs(q[i] - consts[CENTRE, i]) - consts[HALF, i]
            if not (out[i] * out[i] * consts[INV_2BRAKE, i] + near <= -_SLACK):
                return -1
    elif mode == RATED:
        over = False
        for i in range(n):
            if abs(out[i] - last[i]) > step:
                over = True
        if over:
            for i in range(n):
                c = min(max(out[i], last[i] - step), last[i] + step)
                if c != out[i]:
                    limited = True
                out[i] = c
    for i in range(n):
        clipped[i] = out[i] != cmd[i]
    return code + 2 * limited


@kernel
def state_within(q, dq, max_speed2):
    """Whether the measured state passes the loop's state check clearly: ``|dq|^2`` [rad^2/s^2]
    below ``max_speed2`` by more than rounding and ``|q|^2`` finite (and far from overflow).
    False: the loop's exact check decides (a stop, its reason, the exception)."""
    s = 0.0
    for i in range(dq.shape[0]):
        s += dq[i] * dq[i]
    p = 0.0
    for i in range(q.shape[0]):
        p += q[i] * q[i]
    return s <= max_speed2 * (1.0 - _SLACK) and p <= 1e300


def warm_tick() -> None:
    """Load (or compile) :func:`limit_tick` for the loop's argument types now, on dummy
    values (never in the loop; a later call with other types takes the exact route)."""
    fn = compiled()["visadapt.servo.tick_limits"].limit_tick
    z = np.zeros(7)
    fn(z, z, z, z, 1.0, z, z, z, z, np.zeros((4, 7)), 0.0, PLAIN, np.empty(7), np.empty(7, bool))
    fn.disable_compile()
    within = compiled()["visadapt.servo.tick_limits"].state_within
    within(z, z, 1.0)
    within.disable_compile()
    row = compiled()["visadapt.servo.log_row"].write_row
    est = np.zeros(7)
    est.flags.writeable = False  # (the law's estimates are read-only)
    row(np.empty(64), 0.0, z, z, est, z, z, z, z, z, z, z, z, 0.0, False)
    row.disable_compile()


class TickLimits:
    """:func:`limit_tick` bound to one servo loop (module docstring).

    Args:
        limits (nv,): the command limits; guard: the loop's output guard; safety: its
            :class:`~.safety.LoopSafety` (None: none); backend: the law's backend (the fast
            path needs the compiled one: with numpy the loop keeps its numpy checks).
    """

    def __init__(self, limits, guard, safety, backend: str):
        kernels = compiled()["visadapt.servo.tick_limits"] if resolve(backend) == "numba" else None
        self.kernel = kernels.limit_tick if kernels is not None else None
        #: :func:`state_within` compiled (None: the numpy backend), for the loop's state test
        self.state_within = kernels.state_within if kernels is not None else None
        self.limits, self.guard, self.safety = limits, guard, safety
        n = limits.size
        self._mode, self._consts = PLAIN, np.zeros((4, n))
        if safety is not None:
            sup = safety.supervisor
            self._consts = np.array([sup._centre, sup._half, sup._inv_2brake, sup._vmax], float)
            self._mode = VELOCITY if sup.kind == "velocity" else RATED if sup._rated else TORQUE
        self._none = np.zeros(n)
        # the kernel's outputs (scratch: what leaves a tick is the law's command or a copy)
        self._out, self._clipped = np.empty(n), np.empty(n, bool)

    def __call__(self, servo, t: float, q, dq, cmd, rates, x, x_d):
        """``(sent, clipped)`` of the fast path, with the loop's and the supervisor's counts
        updated; None: run the exact checks (nothing was changed)."""
        guard, safety = self.guard, self.safety
        if self.kernel is None or guard.governor is not None or guard.command_bound is not None:
            return None
        mode, last, step = self._mode, self._none, 0.0
        if safety is not None:
            st, sup = safety.state, safety.supervisor
            if st.stopped is not None or not (t - st.t <= sup.lost_after
                                              and t - st.t_frame <= sup.lost_after):
                return None
            last = st.last
            if mode == RATED:
                step = sup._rate * max(t - st.t, 0.0)
        out, clipped = self._out, self._clipped
        if out.size != cmd.size:  # (a command of another size: the exact route says so)
            return None
        try:
            code = self.kernel(cmd, rates, x, x_d, guard.max_err2, self.limits, q, dq, last,
                               self._consts, step, mode, out, clipped)
        except TypeError:  # arrays of other types (read-only, strided): not compiled for
            return None
        if code < 0:
            return None
        if code & 1:
            servo.clipped_updates += 1
        if safety is not None:
            limited = code >> 1
            safety.state = SupervisorState(None, out.copy(), float(t), st.t_frame, st.outliers,
                                           st.run, st.limited + limited)
        return (out.copy(), clipped.copy()) if code else (cmd, servo._no_clip)
