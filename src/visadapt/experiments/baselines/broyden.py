"""Uncalibrated visual servoing with a Broyden-updated image Jacobian (no model at all).

References: M. Jagersand, O. Fuentes, R. Nelson, "Experimental evaluation of uncalibrated
visual servoing for precision manipulation", ICRA 1997 (Broyden's rank-one secant update of
the image Jacobian); K. Hosoda, M. Asada, "Versatile visual servoing without knowledge of true
Jacobian", IROS 1994 (the continuous-time estimator and the servo law).

The estimate is the image Jacobian itself, ``J^ (2N, n)`` [px/rad], stored row-major as the
controller's estimates; the law and the update (continuous-time Broyden, the secant
condition ``J^ dq = dx`` enforced along the direction of motion):

.. math::
    \\dot q = \\hat J^{+}(\\dot x_d - \\alpha \\Delta x),\\qquad
    \\dot{\\hat J} = \\gamma\\,\\frac{(\\dot x - \\hat J \\dot q)\\,\\dot q^T}{\\dot q^T \\dot q + \\delta^2}

With ``gamma = 1 / T`` and the control period T this is Jagersand's discrete update
``J^ += (Dx - J^ Dq) Dq^T / (Dq^T Dq)``; smaller ``gamma`` is the usual relaxed update.
``delta`` [rad/s] keeps the update finite at rest.

Assumptions: a good initial Jacobian (the law is local: ``J J^+`` must stay positive definite
on the error); measured image velocities dx (the secant uses them) and joint velocities;
enough motion in every direction for J^ to track J (no persistent excitation is enforced,
so J^ is only corrected along directions the arm actually moves in); J^ of full rank.
The depth is never estimated (``z_hat`` is reported as NaN).
"""

from __future__ import annotations

import numpy as np

from ...errors import InvalidGain, ShapeError, as_matrix
from .base import pinv
from .reference import ReferenceLaw


class Broyden(ReferenceLaw):
    """Kinematic servoing on a Broyden-estimated image Jacobian.

    Args:
        J0: initial image Jacobian (2N, n) [px/rad].
        nq: configuration size; alpha: image error gain [1/s].
        gain: gamma [1/s] of the update (default: alpha).
        delta: regulariser [rad/s] of the update's denominator.
    """

    name = "broyden"

    def __init__(self, J0, nq: int, *, alpha: float, gain: float | None = None,
                 delta: float = 1e-3):
        J0 = np.asarray(J0, dtype=float)
        if J0.ndim != 2 or J0.shape[0] % 2:
            raise ShapeError("J0", ("2N", "n"), J0.shape)
        J0 = as_matrix(J0, "J0", J0.shape)
        gain = alpha if gain is None else gain
        for nm, v in (("alpha", alpha), ("gain", gain), ("delta", delta)):
            if not (np.isfinite(v) and v > 0):
                raise InvalidGain(nm, f"must be a positive number, got {v!r}")
        self.N, self.n, self.nq = J0.shape[0] // 2, J0.shape[1], int(nq)
        self.alpha, self.gain, self.delta = float(alpha), float(gain), float(delta)
        self._init_estimates(J0.ravel())

    def jacobian(self, est=None) -> np.ndarray:
        """J^ (2N, n) [px/rad] of ``est`` (default: the current estimates)."""
        return (self._est if est is None else est).reshape(2 * self.N, self.n)

    def reference(self, t, q, dq, x, dx, x_d, dx_d, est):
        """The law's reference (see :meth:`Baseline.reference`): joint reference velocity [rad/s],
        estimate rates, z_hat [m], sigma_min."""
        J = self.jacobian(est)
        Jp, sigma = pinv(J)
        dq_r = Jp @ (dx_d - self.alpha * (x - x_d))
        dJ = self.gain * np.outer(dx - J @ dq, dq) / (float(dq @ dq) + self.delta ** 2)
        return dq_r, dJ.ravel(), np.full(self.N, np.nan), sigma
