"""One row of the servo loop's log, copied in one compiled call.

:meth:`ServoLog.row <visadapt.servo.log.ServoLog.row>` records every update as one row of a
float table: the joint state [rad, rad/s], the estimates, the measured image and its
velocity [px, px/s], the target [px, px/s], the command and the command sent [N m or
rad/s], the depths [m], the sliding vector [rad/s], the smallest singular value
[px m/rad] and the damping flag. :func:`write_row` copies them into the row in a single
call instead of a ``numpy.concatenate`` and three element stores (each numpy call on a
few values costs about a microsecond of dispatch). A copy rounds nothing: the row holds
the same values either way (tests/test_log_row.py compares the two).

It adds nothing to the law: the log is an observer, outside Theorem 1's proof.
"""

from __future__ import annotations

from .._numerics.jit import kernel

__all__ = ["write_row"]


@kernel
def _put(row, j, a):
    """Copy ``a`` into ``row[j:j + a.size]``; returns ``j + a.size``."""
    for i in range(a.shape[0]):
        row[j + i] = a[i]
    return j + a.shape[0]


@kernel
def write_row(row, t_rel, q, dq, estimates, x, dx, x_d, dx_d, command, sent, z_hat, s,
              sigma, damped):
    """``row = [t_rel, q, dq, estimates, x, dx, x_d, dx_d, command, sent, z_hat, s, sigma,
    damped]`` (the log's column order; ``damped`` stored as 1.0 / 0.0). Returns the number
    of values written, or -1 (nothing written) when their sizes do not fill the row."""
    n = (q.shape[0] + dq.shape[0] + estimates.shape[0] + x.shape[0] + dx.shape[0]
         + x_d.shape[0] + dx_d.shape[0] + command.shape[0] + sent.shape[0] + z_hat.shape[0]
         + s.shape[0])
    if n + 3 != row.shape[0]:
        return -1
    row[0] = t_rel
    j = _put(row, 1, q)
    j = _put(row, j, dq)
    j = _put(row, j, estimates)
    j = _put(row, j, x)
    j = _put(row, j, dx)
    j = _put(row, j, x_d)
    j = _put(row, j, dx_d)
    j = _put(row, j, command)
    j = _put(row, j, sent)
    j = _put(row, j, z_hat)
    j = _put(row, j, s)
    row[j] = sigma
    row[j + 1] = 1.0 if damped else 0.0
    return j + 2
