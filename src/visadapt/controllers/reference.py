"""Joint reference velocity and acceleration (eqs. 22-24), shared by the three laws.

.. math::
    \\dot x_r = \\dot x_d - \\alpha \\Delta x, \\qquad
    \\dot q_r = \\hat J^{*+} \\hat z(q) \\dot x_r                              (eq. 22)

    \\ddot q_r = \\hat J^{*+}[\\hat z \\ddot x_r + \\dot{\\hat z} \\dot x_r - \\dot{\\hat J}^* \\dot q_r]
               + (I - \\hat J^{*+} \\hat J^*) \\dot{\\hat J}^{*T} \\hat J^{*+T} \\dot q_r     (eq. 23)

With N feature points ``z_hat`` is the block diagonal of the per-point depths (each repeated
for the point's two pixel coordinates). ``d/dt J*^`` and ``d/dt z_hat`` include the estimate
rates of the adaptation law that is running (:func:`visadapt.regressors.image.J_star_rate`).

The pseudo-inverse may be damped, ``A^+ = A^T (A A^T + lambda^2 I)^-1`` (robust mode's
rank-loss guard); eq. 23 is then differentiated exactly for that inverse, including the rate
of ``lambda`` when it depends on sigma_min(J*^). With ``lambda = 0`` the formula below is
algebraically eq. 23: with ``y = (A A^T)^-1 z_hat dx_r`` one has ``A^{+T} dq_r = y``.

:func:`reference_velocity` takes the SVD of J*^ (the reference route). The controllers' hot
path uses :func:`gram_inverse` instead: the same inverse and sigma_min from the 2N x 2N Gram
matrix (closed form for one point), falling back to the SVD near rank loss.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Reference:
    """eq. 22 evaluated: everything eq. 23 and the laws need again.

    Attributes:
        J_hat: J*^ (2N x n) [px m/rad].
        z_hat: per-coordinate estimated depth (2N,) [m] (z_hat_k repeated twice).
        dx_r: image reference velocity (2N,) [px/s].
        dq_r: joint reference velocity (n,) [rad/s].
        y: ``(J J^T + lambda^2)^-1 z_hat dx_r`` (2N,), so that ``dq_r = J^T y``.
        G: ``(J J^T + lambda^2)^-1`` (2N x 2N).
        sigma_min: smallest singular value of J*^.
        damping: lambda used (0 in paper mode).
        u_min, v_min: singular vectors of sigma_min (for d sigma_min / dt).
        nu: null-space velocity (n,) of the posture option, or None. With it
            ``dq_r = J^+ z_hat dx_r + (I - J^+ J) nu``, still ``J dq_r = z_hat dx_r``.
    """

    J_hat: np.ndarray
    z_hat: np.ndarray
    dx_r: np.ndarray
    dq_r: np.ndarray
    y: np.ndarray
    G: np.ndarray
    sigma_min: float
    damping: float
    u_min: np.ndarray
    v_min: np.ndarray
    damping_slope: float = 0.0  # d lambda / d sigma_min
    nu: np.ndarray | None = None


def reference_velocity(J_hat, z_hat_points, dx_d, error, alpha, damping=None,
                       nu=None) -> Reference:
    """eq. 22: dq_r = J*^+ z_hat dx_r with dx_r = dx_d - alpha Delta x.

    With ``nu`` (redundant arms, off by default) the null-space term ``(I - J^+ J) nu`` is
    added; it leaves ``J*^ dq_r = z_hat dx_r`` (hence eqs. 26-27) unchanged.

    Args:
        J_hat: J*^ (2N x n).
        z_hat_points: estimated depths (N,) [m].
        dx_d: desired image velocity (2N,) [px/s].
        error: Delta x = x - x_d (2N,) [px].
        alpha: image error gain [1/s].
        damping: None (exact inverse, paper) or a callable ``sigma_min -> (lambda, dlambda/dsigma)``.
    """
    U, S, Vt = np.linalg.svd(J_hat, full_matrices=False)
    sigma_min = float(S[-1])
    lam, slope = (0.0, 0.0) if damping is None else damping(sigma_min)
    z_hat = np.repeat(z_hat_points, 2)
    dx_r = dx_d - alpha * error
    # (J J^T + lam^2)^-1 from the SVD: U diag(1/(s^2+lam^2)) U^T
    G = (U / (S**2 + lam**2)) @ U.T
    y = G @ (z_hat * dx_r)
    if nu is None:
        return Reference(J_hat, z_hat, dx_r, J_hat.T @ y, y, G, sigma_min, lam, U[:, -1], Vt[-1],
                         slope)
    # dq_r = J^T (y - G J nu) + nu: keep y_tilde = y - G J nu in place of y (see eq. 23 below)
    y = y - G @ (J_hat @ nu)
    return Reference(J_hat, z_hat, dx_r, J_hat.T @ y + nu, y, G, sigma_min, lam, U[:, -1],
                     Vt[-1], slope, nu)


def reference_acceleration(ref: Reference, dJ_hat, dz_hat_points, ddx_r,
                           dnu=None) -> np.ndarray:
    """eq. 23: joint reference acceleration [rad/s^2].

    With the posture option, differentiating ``J^T (y - G J nu) + nu`` gives the same
    expression with ``y`` replaced by ``y_tilde = y - G J nu`` (what :class:`Reference`
    stores) and dq_r the full reference, plus ``(I - J^+ J) d nu/dt``.

    Args:
        ref: the eq. 22 evaluation at the same instant.
        dJ_hat: d/dt J*^ (2N x n), estimate rates included.
        dz_hat_points: d/dt z_hat (N,) [m/s], estimate rates included.
        ddx_r: ddx_d - alpha (dx - dx_d) (2N,) [px/s^2].
        dnu: d/dt of the null-space velocity (posture option only).
    """
    J, y = ref.J_hat, ref.y
    v_dot = ref.z_hat * ddx_r + np.repeat(dz_hat_points, 2) * ref.dx_r
    inner = v_dot - dJ_hat @ ref.dq_r - J @ (dJ_hat.T @ y)
    if ref.damping:  # d/dt (lambda^2) term of the damped inverse
        dsigma = float(ref.u_min @ dJ_hat @ ref.v_min)
        inner = inner - 2.0 * ref.damping * ref.damping_slope * dsigma * y
    ddq_r = J.T @ (ref.G @ inner) + dJ_hat.T @ y
    if ref.nu is not None:
        ddq_r += dnu - J.T @ (ref.G @ (J @ dnu))
    return ddq_r


# -- the hot path: the inverse from the small Gram matrix ----------------------------------------


class GramInverse:
    """``(J J^T + lambda^2 I)^-1`` of a wide J (2N x n) and sigma_min(J), without an SVD.

    sigma_min^2 is the smallest eigenvalue of the 2N x 2N Gram matrix ``J J^T`` (closed form
    for 2 x 2, ``eigh`` otherwise). Squaring the condition number costs accuracy only near
    rank loss, so below ``rcond`` (``lambda_min < rcond lambda_max``, i.e. cond(J) above
    1/sqrt(rcond) = 1000) the SVD route of :func:`reference_velocity` is used instead.
    Build with :func:`gram_inverse`; :meth:`apply` multiplies a vector (2N,).

    Attributes:
        sigma_min: smallest singular value of J.
        damping: lambda (0 without damping); damping_slope: d lambda / d sigma_min.
    """

    __slots__ = ("sigma_min", "damping", "damping_slope", "_g", "_M", "_J", "_pair", "_abd")

    def apply(self, v: np.ndarray) -> np.ndarray:
        """``(J J^T + lambda^2 I)^-1 v``."""
        g = self._g
        if g is not None:
            g00, g01, g11 = g
            v0, v1 = v.tolist()
            return np.array((g00 * v0 + g01 * v1, g01 * v0 + g11 * v1))
        return self._M @ v

    @property
    def matrix(self) -> np.ndarray:
        """``(J J^T + lambda^2 I)^-1`` (2N x 2N)."""
        if self._g is not None:
            g00, g01, g11 = self._g
            return np.array([[g00, g01], [g01, g11]])
        return self._M


def gram_inverse(J: np.ndarray, damping=None, rcond: float = 1e-6) -> GramInverse:
    """:class:`GramInverse` of J (2N x n, 2N <= n) with the damping of
    :func:`reference_velocity` (None, or ``sigma_min -> (lambda, dlambda/dsigma)``)."""
    out = GramInverse()
    out._g = out._M = out._pair = out._abd = None
    out._J = J
    rows = J.shape[0]
    if rows == 2:
        a, b, _, d = (J @ J.T).ravel().tolist()
        lmax = 0.5 * (a + d) + math.hypot(0.5 * (a - d), b)
        lmin = (a * d - b * b) / lmax if lmax > 0 else 0.0
        if lmin > rcond * lmax:
            sigma = math.sqrt(lmin)
            lam, slope = (0.0, 0.0) if damping is None else damping(sigma)
            l2 = lam * lam
            det = (lmin + l2) * (lmax + l2)  # det(G + l2 I), without cancellation
            out._g = ((d + l2) / det, -b / det, (a + l2) / det)
            out._abd = (a, b, d, lmin)
            out.sigma_min, out.damping, out.damping_slope = sigma, lam, slope
            return out
    elif rows > 2:
        w, V = np.linalg.eigh(J @ J.T)
        lmin, lmax = float(w[0]), float(w[-1])
        if lmin > rcond * lmax:
            sigma = math.sqrt(lmin)
            lam, slope = (0.0, 0.0) if damping is None else damping(sigma)
            out._M = (V / (w + lam * lam)) @ V.T
            out._pair = (V[:, 0], None)
            out.sigma_min, out.damping, out.damping_slope = sigma, lam, slope
            return out
    U, S, Vt = np.linalg.svd(J, full_matrices=False)  # near rank loss: the accurate route
    sigma = float(S[-1])
    lam, slope = (0.0, 0.0) if damping is None else damping(sigma)
    out._M = (U / (S**2 + lam**2)) @ U.T
    out._pair = (U[:, -1], Vt[-1])
    out.sigma_min, out.damping, out.damping_slope = sigma, lam, slope
    return out


def singular_pair(J: np.ndarray, gi: GramInverse) -> tuple[np.ndarray, np.ndarray]:
    """Singular vectors ``(u_min, v_min)`` of sigma_min, ``J v = sigma_min u`` (for
    ``d sigma_min / dt = u^T (dJ/dt) v``), from :func:`gram_inverse`'s factorisation."""
    pair = gi._pair
    if pair is not None and pair[1] is not None:
        return pair
    if pair is not None:
        u = pair[0]
    else:
        a, b, d, lmin = gi._abd
        c1 = (b, lmin - a)  # eigenvector candidates of [[a, b], [b, d]] for lmin
        c2 = (lmin - d, b)
        n1, n2 = math.hypot(*c1), math.hypot(*c2)
        u = np.array(c1) / n1 if n1 >= n2 else np.array(c2) / n2
    v = (u @ J) / gi.sigma_min
    gi._pair = (u, v)
    return u, v
