"""The paper's laws with a least-squares reference, for 2N > n or rank-deficient stacks.

**Outside Theorem 1.** The theorem assumes J*^ (2N x n) has full row rank, so that eq. 22's
``dq_r = J*^+ z^ dx_r`` gives ``J*^ dq_r = z^ dx_r`` exactly and eq. 27 holds. With four
corners of a marker (2N = 8) on a 6- or 7-DOF arm, J*^ is tall (8 x 6) or rank deficient
(8 x 7 of rank at most 6: the points move with one rigid twist), and ``(J*^ J*^T)^-1`` of eq.
22 does not exist. Here the reference is the least-squares one,

.. math::
    \\dot q_r = \\hat J^{*\\dagger}\\,\\hat z\\,\\dot x_r,\\qquad
    \\hat J^{*\\dagger} = V\\,\\mathrm{diag}\\Big(\\frac{\\sigma_i}{\\sigma_i^2 + \\lambda^2}\\Big)U^T
    \\ (\\sigma_i > r\\,\\sigma_1),\\quad \\lambda = \\epsilon\\,\\sigma_1

(truncated below ``rcond`` r, damped by ``epsilon``: J*^ of an adapted model is only nearly
rank deficient), which minimises ``|J*^ dq_r - z^ dx_r|``. Then
``J*^ dq_r = P z^ dx_r`` with P the projector onto the range of J*^, and eq. 27 gains the
term ``(I - P) z^ dx_r``: it vanishes when the desired image motion is one the estimated
model can produce (a *realizable* target, e.g. the image of a rigid pose trajectory, and
estimates consistent with it). Convergence is therefore shown by measurement only.

Everything else is the paper's: eqs. 30-31 (or 37-38 for the transpose law: xi = dq) with
the regressors of :func:`visadapt.laws.image_model.kinematic_regressors`, robust mode's
gain ramp, normalised gradient and dead zone (no parameter set: no leakage) when the mode is
robust (its damping and rank guard are replaced by the truncation and damping above), and
for the torque laws eq. 28 / 35 and eq. 29 through
:class:`~visadapt.experiments.baselines.torque_form.TorqueForm` (``ddq_r`` there is the exact
directional derivative of this reference, by central differences).
"""

from __future__ import annotations

import numpy as np

from ...errors import InputError, InvalidGain, as_gain
from ...laws.robust import least_squares_inverse
from ...laws.torque import INVERSE_JACOBIAN, TRANSPOSE_JACOBIAN
from .base import ImageModel
from .reference import ReferenceLaw
from .torque_form import TorqueForm

KINDS = ("inverse-jacobian", "transpose-jacobian", "kinematic")
__all__ = ["KINDS", "LeastSquaresReference", "least_squares_controller", "least_squares_inverse"]


class LeastSquaresReference(ReferenceLaw):
    """eq. 22 with the least-squares inverse and the kinematic adaptation (eq. 39 / 30-31,
    or 37-38 with ``with_reference=False``).

    Args:
        image: :class:`~visadapt.regressors.image.ImageRegressor`.
        a_z_hat, a_zperp_hat: initial estimates; gains: :class:`~visadapt.laws.Gains`.
        robust: :class:`~visadapt.laws.Robustness` or None (paper mode).
        with_reference: regressors along dq_r (True) or the measured dq (False).
        rcond, damping: truncation and relative damping of the inverse.
        backend: law-kernel backend.
    """

    name = "kinematic-ls"

    def __init__(self, image, *, a_z_hat, a_zperp_hat, gains, robust=None,
                 with_reference: bool = True, rcond: float = 1e-6, damping: float = 1e-3,
                 backend: str = "auto"):
        for nm, v in (("rcond", rcond), ("damping", damping)):
            if not (np.isfinite(v) and 0 <= v < 1):
                raise InvalidGain(nm, f"must be in [0, 1), got {v!r}")
        self.model = ImageModel(image, backend)
        self.N, self.n, self.nq = image.N, image.n, image.robot.model.nq
        self.m1, self.m2 = image.m1, image.m2
        G = gains.matrices(self.n, 2 * self.N, 0, self.m1, self.m2)
        self.alpha, self.Gamma_z, self.Gamma_perp = G.alpha, G.Gamma_z, G.Gamma_perp
        self.robust, self.with_reference = robust, bool(with_reference)
        self.rcond, self.damping = float(rcond), float(damping)
        self._init_estimates(np.concatenate([np.asarray(a_z_hat, float).ravel(),
                                             np.asarray(a_zperp_hat, float).ravel()]))

    def estimate_slices(self):
        """Where the estimates sit in :attr:`estimates` (as :meth:`Controller.estimate_slices`)."""
        return slice(0, 0), slice(0, self.m1), slice(self.m1, self.m1 + self.m2)

    def star_jacobian(self, q, x, x_d, est) -> np.ndarray:
        """J*^ (2N, n) [px m/rad] (eq. 20) at q for the estimates ``est``."""
        m = self.model
        JA = m.features(q)[1]
        w = m.weights(est[:self.m1], est[self.m1:])
        return m.kernels.image_jacobian(JA, w[0], w[1], 0.5 * (x + x_d))

    def reference(self, t, q, dq, x, dx, x_d, dx_d, est):
        """The law's reference (see :meth:`Baseline.reference`): joint reference velocity [rad/s],
        estimate rates, z_hat [m], sigma_min."""
        m, m1 = self.model, self.m1
        a_z, a_perp = est[:m1], est[m1:]
        A, JA, _, _ = m.features(q)
        w = m.weights(a_z, a_perp)
        z_hat = m.depth(A, w)
        mid = 0.5 * (x + x_d)
        J = m.kernels.image_jacobian(JA, w[0], w[1], mid)
        Jd, sigma = least_squares_inverse(J, self.rcond, self.damping)
        error = x - x_d
        dx_r = dx_d - self.alpha * error
        dq_r = Jd @ (np.repeat(z_hat, 2) * dx_r)
        Y_star, Y_perp = m.regressors(A, JA, dq_r if self.with_reference else dq, dx_r, mid)
        da_z, da_perp = m.rates.kinematic_rates(Y_star, Y_perp, error, self.Gamma_z, self.Gamma_perp)
        rb = self.robust
        if rb is not None:
            c = m.constants
            a0 = self.initial_estimates
            measures = (float(rb.y_ref_z or 0.0), float(rb.y_ref_perp or 0.0),
                        float(rb.dead_zone), 0.0, 0.0)  # no rank guard
            no_set = np.zeros((2, a0.size))
            no_set[1] = np.inf  # no parameter set: no leakage
            leak = (np.ascontiguousarray(no_set[:, :m1]), np.ascontiguousarray(no_set[:, m1:]), 0.0)
            da_z, da_perp = m.rates.robust_kinematic_rates(
                (da_z, da_perp), (Y_star, Y_perp), error, rb.ramp(t - self._t0), (a_z, a_perp),
                leak, measures,
                (sigma, np.zeros(2 * self.N), np.zeros(self.n)), (JA, c[0], c[2], c[4], mid))
        return dq_r, np.concatenate([da_z, da_perp]), z_hat, sigma


def least_squares_controller(kind: str, image, dynamics=None, *, gains, a_z_hat, a_zperp_hat,
                             a_d_hat=None, robust=None, **options):
    """The paper's law ``kind`` with the least-squares reference: the kinematic scheme as a
    velocity controller, the torque laws through :class:`TorqueForm` with eq. 28 / 35 and the
    dynamic adaptation eq. 29 / 36 (the scenario's K, K1, Gamma_d). Named ``"<kind>-ls"``."""
    if kind not in KINDS:
        raise InputError(f"unknown controller '{kind}'; valid: {', '.join(KINDS)}")
    ref = LeastSquaresReference(image, a_z_hat=a_z_hat, a_zperp_hat=a_zperp_hat, gains=gains,
                                robust=robust, with_reference=kind != "transpose-jacobian",
                                **options)
    ref.name = f"{kind}-ls"
    if kind == "kinematic":
        return ref
    n, p = image.n, dynamics.p
    G = gains.matrices(n, 2 * image.N, p, image.m1, image.m2)
    feedback = INVERSE_JACOBIAN if kind == "inverse-jacobian" else TRANSPOSE_JACOBIAN
    return TorqueForm(ref, dynamics, a_d_hat=a_d_hat, K=G.K, Gamma_d=G.Gamma_d, feedback=feedback,
                      K1=as_gain(gains.K1, "K1", 2 * image.N), name=f"{kind}-ls",
                      ramp=None if robust is None else robust.ramp)
