"""Joint limits respected by redundancy resolution: a saturated limit-avoidance velocity in
the null space of J*^, and the null-space velocity the law steps on.

For every joint of the end-effector chain with finite URDF position limits ``[lo, hi]`` (range ``r = hi - lo``) a band
of width ``b = band r`` inside each limit is where the term acts; ``d`` is how deep the
joint is in it (``d = q - (hi - b)`` or ``(lo + b) - q``, 0 outside the bands). The
velocity is the negative gradient of the criterion (Liegeois' gradient projection with a
barrier that is flat in the middle of the range)

    H(q) = sum_i (nu_max,i^2 / k) log cosh(k d_i / nu_max,i),
    nu_i = -dH/dq_i = -+ nu_max,i tanh(k d_i / nu_max,i),   nu_max,i = k b_i,

quadratic (a spring of rate k [1/s]) near the band's edge and saturated at ``k b_i`` [rad/s]
(``0.76 k b_i`` at the limit itself): bounded by construction, C^1 in q, zero in the middle of the range (so it
changes nothing on a motion that stays away from the limits). k is the image gain alpha of
eq. 22 (the task's own rate: a joint pushed into the band at speed v settles about
``b atanh(v / (k b)) ~ v / alpha`` deep, so the margin left is ``b - v / alpha`` for null-space
drifts slower than ``0.76 alpha b``); b the one number, ``Robustness.limit_band`` (0.1).
Its rate along dq is
``dnu_i = -k sech^2(k d_i / nu_max,i) dd_i/dt``. The law adds ``(I - J*^+ J*^) nu`` to
dq_r (:func:`visadapt.laws.reference.with_posture`) and the rate of that to eq. 23.

Proof. Undamped, ``J*^ (I - J*^+ J*^) = 0``: ``J*^ dq_r = z_hat dx_r`` holds as without
the term, so eqs. 26-27 and V2 (step 2) are untouched; the torque laws' V1 holds for any
dq_r whose exact rate enters ddq_r (step 1), and nu and dnu are bounded for bounded dq
(steps 3-4). Along the term H decreases: ``dH/dt = grad H . (J*^+ z_hat dx_r) - nu^T (I -
J*^+ J*^) nu`` and the projector is positive semi-definite, so only the task's own motion can
push a joint towards its limit. While the inverse is damped (robust mode's damped
pseudo-inverse) the term leaks ``lambda^2 G J*^ nu`` into the task: as that measure, left
while active. With n = 2N (a square J*^) the null space is empty: the projected term is 0
and the limits are not defended (the task alone fixes q); with the least-squares reference
(2N above the rank of J*^) it is off.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .._numerics.jit import kernel
from ..errors import InvalidGain, as_vector

__all__ = ["limit_velocity", "limit_criterion", "NullSpaceVelocity"]


@kernel
def joint_limit_term(q, dq, lo, hi, band, rate):
    """``(nu, dnu)`` of one joint at q [rad] moving at dq [rad/s], limits lo, hi [rad]
    (module docstring; ``band`` the fraction of the range, ``rate`` k [1/s])."""
    b = band * (hi - lo)
    top = rate * b  # nu_max
    d_hi, d_lo = q - (hi - b), (lo + b) - q
    if d_hi > 0.0:
        t = math.tanh(rate * d_hi / top)
        return -top * t, -rate * (1.0 - t * t) * dq
    if d_lo > 0.0:
        t = math.tanh(rate * d_lo / top)
        return top * t, -rate * (1.0 - t * t) * dq
    return 0.0, 0.0


@kernel
def limit_velocity(q, dq, lo, hi, band, rate):
    """``(nu, dnu)`` (each (k,)) of the limit term for joints at q (k,) [rad] moving at dq
    [rad/s] (:func:`joint_limit_term` per joint)."""
    nu, dnu = np.zeros(q.shape[0]), np.zeros(q.shape[0])
    for i in range(q.shape[0]):
        nu[i], dnu[i] = joint_limit_term(q[i], dq[i], lo[i], hi[i], band, rate)
    return nu, dnu


@kernel
def add_limit_velocity(out, q, dq, iq, iv, lo, hi, band, rate):
    """``out[0] += nu``, ``out[1] += dnu`` (out (2, n)) for the bounded joints: q index
    ``iq[i]``, v index ``iv[i]`` (the law's step: one call, no temporaries)."""
    for i in range(iq.shape[0]):
        nu, dnu = joint_limit_term(q[iq[i]], dq[iv[i]], lo[i], hi[i], band, rate)
        out[0, iv[i]] += nu
        out[1, iv[i]] += dnu


def limit_criterion(q, lo, hi, band: float, rate: float) -> float:
    """``H(q)`` of the module docstring [rad^2/s]: ``limit_velocity``'s nu is ``-dH/dq``."""
    q, lo, hi = (np.asarray(a, dtype=float) for a in (q, lo, hi))
    b = band * (hi - lo)
    top = rate * b
    d = np.maximum(np.maximum(q - (hi - b), (lo + b) - q), 0.0)
    return float(np.sum(top**2 / rate * np.log(np.cosh(rate * d / top))))


def _bounded_joints(model, chain):
    """(q indices, v indices, lo, hi) of the 1-to-1 joints of ``chain`` (joint ids) with
    finite position limits."""
    iq, iv = [], []
    for j in chain:
        jm = model.joints[j]
        if jm.nq == jm.nv:
            iq.extend(range(jm.idx_q, jm.idx_q + jm.nq))
            iv.extend(range(jm.idx_v, jm.idx_v + jm.nv))
    iq, iv = np.asarray(iq, dtype=np.int64), np.asarray(iv, dtype=np.int64)
    lo = np.asarray(model.lowerPositionLimit, dtype=float)[iq]
    hi = np.asarray(model.upperPositionLimit, dtype=float)[iq]
    keep = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
    return iq[keep], iv[keep], lo[keep], hi[keep]


class NullSpaceVelocity:
    """The velocity nu (n,) a law projects into the null space of J*^, and its rate: the
    posture option ``k_n (q_rest - q)`` plus robust mode's limit term (module docstring).

    Args:
        model: the Pinocchio model; posture_gain: k_n [1/s] (0: off); q_rest: its rest
            configuration (nq,) (default: neutral); band, rate: the limit term's
            (``Robustness.limit_band``, 0: off; the image gain alpha [1/s]).
        limit_fn: the compiled :func:`add_limit_velocity` (the controller's backend).
        chain: the joints the limit term acts on (default: all); the controllers give the
            end-effector chain, the joints that move the features (a gripper's finger is
            not the image task's to move).
    """

    def __init__(self, model, posture_gain: float = 0.0, q_rest=None, band: float = 0.0,
                 rate: float = 0.0, limit_fn=add_limit_velocity, chain=None):
        self.model = model
        self.posture_gain = float(posture_gain)
        if not np.isfinite(self.posture_gain) or self.posture_gain < 0:
            raise InvalidGain("posture_gain", f"must be >= 0, got {posture_gain}")
        self.q_rest = None
        if self.posture_gain:
            self.q_rest = (pin.neutral(model) if q_rest is None
                           else as_vector(q_rest, "q_rest", model.nq).copy())
        self.iq, self.iv, self.lo, self.hi = _bounded_joints(
            model, range(1, model.njoints) if chain is None else chain)
        self.band, self.rate = float(band), float(rate)
        self.limits = bool(self.band > 0 and self.rate > 0 and self.iq.size)
        self._limit_fn = limit_fn
        inner = self.band * (self.hi - self.lo)  # the bands' inner edges
        self._edges = list(zip(self.iq.tolist(), (self.lo + inner).tolist(),
                               (self.hi - inner).tolist(), strict=True)) if self.limits else []
        #: whether any null-space velocity is on (fixed here: the step reads it every period)
        self.active = bool(self.posture_gain) or self.limits

    def acting(self, q: np.ndarray) -> bool:
        """Whether nu can be nonzero at q [rad]: the posture option is on, or a joint is in
        its limit band (in the middle of every range the law skips the term: it is 0)."""
        if self.posture_gain:
            return True
        values = q.tolist()
        for i, low, high in self._edges:
            if not low <= values[i] <= high:
                return True
        return False

    def warm_up(self) -> None:
        """Run the limit kernel once, so that it is loaded before a control loop: it runs only
        once a joint enters its band, which a warm-up step at the neutral pose may not reach."""
        if self.limits:
            nv = self.model.nv
            self.fill(np.empty((2, nv)), pin.neutral(self.model), np.zeros(nv))

    def fill(self, out: np.ndarray, q: np.ndarray, dq: np.ndarray) -> None:
        """Write ``(nu, dnu)`` at q [rad] along dq [rad/s] into ``out`` (2, n)."""
        if self.posture_gain:
            out[0] = self.posture_gain * pin.difference(self.model, q, self.q_rest)
            out[1] = -self.posture_gain * dq
        else:
            out[:] = 0.0
        if self.limits:
            self._limit_fn(out, q, dq, self.iq, self.iv, self.lo, self.hi, self.band, self.rate)
