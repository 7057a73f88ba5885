"""An adaptive tracking law that divides by the estimated depth, with or without projection.

The alternative the paper argues against (its Sec. I: "the tracking control schemes in the
existing work (e.g., Wang2007_TRO, Cheah2007_ICRA, Wang2012b_Mech) rely on the assumption of
invertibility of the estimated depth (or the use of parameter projection to guarantee this)").
Written here in that style, at kinematic level, from the overall kinematics of eq. 4 (a
reconstruction of the structure these laws share, not a copy of any one of them):

.. math::
    \\hat J(q, x) = \\hat Z^{-1}(\\hat J_z^\\perp - X \\hat J_z),\\qquad
    \\dot q_r = \\hat J^{+}\\,\\dot x_r,\\quad \\dot x_r = \\dot x_d - \\alpha \\Delta x

With ``dq = dq_r`` and a full-row-rank ``J^``, ``z^ dx_r = (J^_perp - X J^_z) dq_r`` and the true
``z dx = (J_perp - X J_z) dq_r`` give, row-wise (Property 1 with x in place of eq. 20's mid-point),

.. math::
    z(\\Delta\\dot x + \\alpha\\Delta x) = Y_z^*(q, \\dot q_r, 2x, \\dot x_r)\\Delta a_z
                                     - Y_z^\\perp(q, \\dot q_r)\\Delta a_z^\\perp

so ``V = 1/2 |Dx|^2 + 1/2 Da^T Gamma^-1 Da`` has ``dV/dt = -alpha |Dx|^2 + Dx^T Z^-1 Y Da + ...``.
The unknown ``Z^-1`` is replaced by the estimate (certainty equivalence), the step that needs
the estimated depth to be invertible and of the right sign:

.. math::
    \\dot{\\hat a}_z = -\\Gamma_z Y_z^{*T} z_s \\hat Z^{-1}\\Delta x,\\qquad
    \\dot{\\hat a}_z^\\perp = \\Gamma_z^\\perp Y_z^{\\perp T} z_s \\hat Z^{-1}\\Delta x

(``z_s`` [m], a positive nominal depth, only makes the gains comparable with eqs. 30-31:
``z_s / z^ = 1`` at the nominal depth). The residual ``(Z^-1 - Z^^-1)`` term makes the result
local: it needs ``z^ > 0`` throughout and close to z. With ``z^ < 0`` the reference and the
adaptation both change sign and the error is driven away.

**Projection** (``z_min`` [m] > 0, a priori knowledge of a lower bound on the depth, which the
paper's laws do not need): the depth used is ``max(z^, z_min)``, and while ``z^_k < z_min`` the
rates lose their component that lowers ``z^_k`` and gain a restoring one that returns the
estimate to ``{z^_k >= z_min}`` at rate ``alpha`` (a continuous-time version of the projection
onto that set at the current q, whose normal is ``g_k = d z^_k / d a_z``).
"""

from __future__ import annotations

import numpy as np

from ...errors import InvalidGain, as_gain
from .base import ImageModel, pinv
from .reference import ReferenceLaw, finite_or_zero


class DepthDividing(ReferenceLaw):
    """Adaptive tracking with the inverse of the estimated depth (kinematic level).

    Args:
        image: :class:`~visadapt.regressors.image.ImageRegressor`.
        a_z_hat, a_zperp_hat: initial estimates (m1,), (m2,).
        alpha: image error gain [1/s]; Gamma_z, Gamma_perp: adaptation gains (as eqs. 30-31).
        depth_scale: z_s [m] > 0 (see module docstring).
        z_min: projection's lower depth bound [m] (None: no projection).
        backend: law-kernel backend.
    """

    name = "depth-dividing"

    def __init__(self, image, *, a_z_hat, a_zperp_hat, alpha: float, Gamma_z, Gamma_perp,
                 depth_scale: float, z_min: float | None = None, backend: str = "auto"):
        for nm, v in (("alpha", alpha), ("depth_scale", depth_scale)):
            if not (np.isfinite(v) and v > 0):
                raise InvalidGain(nm, f"must be a positive number, got {v!r}")
        if z_min is not None and not (np.isfinite(z_min) and z_min > 0):
            raise InvalidGain("z_min", f"must be a positive depth [m] or None, got {z_min!r}")
        self.model = ImageModel(image, backend)
        self.N, self.n, self.nq = image.N, image.n, image.robot.model.nq
        self.m1, self.m2 = image.m1, image.m2
        self.alpha, self.depth_scale = float(alpha), float(depth_scale)
        self.z_min = None if z_min is None else float(z_min)
        if self.z_min is not None:
            self.name = "depth-dividing-projected"
        self.Gamma_z = as_gain(Gamma_z, "Gamma_z", self.m1, allow_zero=True)
        self.Gamma_perp = as_gain(Gamma_perp, "Gamma_perp", self.m2, allow_zero=True)
        self._init_estimates(np.concatenate([np.asarray(a_z_hat, float).ravel(),
                                             np.asarray(a_zperp_hat, float).ravel()]))

    def estimate_slices(self):
        """Where the estimates sit in :attr:`estimates` (as :meth:`Controller.estimate_slices`)."""
        return slice(0, 0), slice(0, self.m1), slice(self.m1, self.m1 + self.m2)

    def reference(self, t, q, dq, x, dx, x_d, dx_d, est):
        """The law's reference (see :meth:`Baseline.reference`): joint reference velocity [rad/s],
        estimate rates, z_hat [m], sigma_min."""
        m = self.model
        a_z, a_perp = est[:self.m1], est[self.m1:]
        A, JA, _, _ = m.features(q)
        w = m.weights(a_z, a_perp)
        z_hat = m.depth(A, w)
        z_used = z_hat if self.z_min is None else np.maximum(z_hat, self.z_min)
        J = m.overall_jacobian(JA, w, x, z_used)
        Jp, sigma = pinv(finite_or_zero(J))
        error = x - x_d
        dx_r = dx_d - self.alpha * error
        dq_r = Jp @ dx_r
        Y_star, Y_perp = m.regressors(A, JA, dq_r, dx_r, x)
        weighted = self.depth_scale * error / np.repeat(z_used, 2)
        da_z = -self.Gamma_z @ (Y_star.T @ weighted)
        da_perp = self.Gamma_perp @ (Y_perp.T @ weighted)
        if self.z_min is not None:
            da_z = self._project(A, z_hat, da_z)
        return dq_r, finite_or_zero(np.concatenate([da_z, da_perp])), z_hat, sigma

    def _project(self, A, z_hat, da_z):
        """Projection of the a_z rate for the points with ``z^_k < z_min``."""
        c = self.model.constants
        for k in np.flatnonzero(z_hat < self.z_min):
            g = A[k] @ c[0] + c[2]  # d z^_k / d a_z (m1,)
            gg = float(g @ g)
            if gg <= 0.0:
                continue
            lower = float(g @ da_z)
            if lower < 0.0:  # remove what lowers z^_k further
                da_z = da_z - (lower / gg) * g
            da_z = da_z + (self.alpha * (self.z_min - z_hat[k]) / gg) * g
        return da_z
