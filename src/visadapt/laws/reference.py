"""The joint reference of the torque laws and eq. 39: eqs. 22-23, written once.

Kernels as in :mod:`visadapt.laws.image_model`. ``dq_r = J*^+ z_hat dx_r`` (eq. 22) with
``J*^+ = J^T (J J^T + lambda^2 I)^-1`` (lambda = 0 in paper mode: the exact right inverse),
and its exact time derivative with the estimate rates (eq. 23).

Proof: eq. 22 makes ``J*^ dq_r = z_hat dx_r``, on which eqs. 26-27 rest; the damped inverse
of robust mode (lambda > 0 below the damping threshold) leaves a bounded term in eq. 27
while it acts (``docs/robust.md``); eq. 23 stays the exact rate either way.
"""

from __future__ import annotations

import math

import numpy as np

from .._numerics.jit import kernel

# mv/vm/mm: hand loops when compiled (Numba's @ measured ~15 % slower per Panda step)
from .._numerics.linalg import dot, mm, mv, vm
from .robust import damping


@kernel
def gram_inverse(J, damping_sigma, lam_max, rcond):
    """``G = (J J^T + lambda^2 I)^-1`` of a wide J (2N, n), sigma_min(J) and its singular pair.

    sigma_min^2 is the smallest eigenvalue of ``J J^T`` (closed form for one point); below
    ``rcond`` (``lambda_min < rcond lambda_max``) the SVD of J is used, which does not square
    the condition number. lambda is robust mode's damping (:func:`robust.damping`, 0 when
    ``damping_sigma <= 0``).

    Returns:
        ``(G, sigma_min, lambda, dlambda/dsigma, u_min, v_min)`` with
        ``J v_min = sigma_min u_min``.
    """
    rows = J.shape[0]
    JJt = mm(J, J.T)
    G = np.empty((rows, rows))
    if rows == 2:
        a, b, d = JJt[0, 0], JJt[0, 1], JJt[1, 1]
        lmax = 0.5 * (a + d) + math.hypot(0.5 * (a - d), b)
        lmin = (a * d - b * b) / lmax if lmax > 0.0 else 0.0
        if lmin > rcond * lmax:
            sigma = math.sqrt(lmin)
            lam, slope = damping(sigma, damping_sigma, lam_max)
            l2 = lam * lam
            det = (lmin + l2) * (lmax + l2)  # det(J J^T + l2 I), without cancellation
            G[0, 0], G[0, 1], G[1, 0], G[1, 1] = (d + l2) / det, -b / det, -b / det, (a + l2) / det
            c1, c2 = (b, lmin - a), (lmin - d, b)  # eigenvector candidates for lmin
            n1, n2 = math.hypot(c1[0], c1[1]), math.hypot(c2[0], c2[1])
            u_min = np.empty(2)
            if n1 >= n2:
                u_min[0], u_min[1] = c1[0] / n1, c1[1] / n1
            else:
                u_min[0], u_min[1] = c2[0] / n2, c2[1] / n2
            return G, sigma, lam, slope, u_min, vm(u_min, J) * (1.0 / sigma)
    elif rows > 2:
        w, V = np.linalg.eigh(JJt)
        if w[0] > rcond * w[-1]:
            sigma = math.sqrt(w[0])
            lam, slope = damping(sigma, damping_sigma, lam_max)
            G[:] = mm(V / (w + lam * lam), V.T)
            u_min = np.ascontiguousarray(V[:, 0])
            return G, sigma, lam, slope, u_min, vm(u_min, J) * (1.0 / sigma)
    U, S, Vt = np.linalg.svd(J, full_matrices=False)  # near rank loss: the accurate route
    sigma = S[-1]
    lam, slope = damping(sigma, damping_sigma, lam_max)
    G[:] = mm(U / (S * S + lam * lam), U.T)
    return G, sigma, lam, slope, np.ascontiguousarray(U[:, -1]), np.ascontiguousarray(Vt[-1])


@kernel
def depth_scaled(z, w):
    """``z_hat w`` (2N,): the depths z (N,) [m] times an image-space vector w (2N,), each
    point's depth on its two rows (eq. 22's ``z_hat dx_r``)."""
    return np.repeat(z, 2) * w


@kernel
def reference_velocity(J, G, z_hat, dx_d, error, alpha):
    """eq. 22: ``dx_r = dx_d - alpha Delta x``, ``dq_r = J*^+ z_hat dx_r`` [rad/s].

    ``J*^+ = J^T G`` (the damped inverse in robust mode).

    Returns:
        ``(dx_r, y, dq_r)`` with ``dq_r = J^T y``: y is what eq. 23 needs again.
    """
    dx_r = dx_d - alpha * error
    y = mv(G, depth_scaled(z_hat, dx_r))
    return dx_r, y, vm(y, J)


@kernel
def with_posture(J, G, y, nu):
    """The posture option: eq. 22's ``(y, dq_r = J^T y)`` plus ``(I - J^+ J) nu`` (nu (n,)
    [rad/s]), as ``(y - G J nu, J^T (y - G J nu) + nu)``; it leaves ``J*^ dq_r = z_hat dx_r``
    (eqs. 26-27) unchanged."""
    y_nu = y - mv(G, mv(J, nu))
    return y_nu, vm(y_nu, J) + nu


@kernel
def reference_acceleration(J, G, y, dq_r, z_hat, dz_hat, dx_r, ddx_r, dJ, lam, slope, u_lam, v_lam):
    """eq. 23, the joint reference acceleration [rad/s^2], exact with the estimate rates:

    .. math::
        \\ddot q_r = \\hat J^{*+}[\\hat z \\ddot x_r + \\dot{\\hat z} \\dot x_r - \\dot{\\hat J}^* \\dot q_r]
                   + (I - \\hat J^{*+} \\hat J^*) \\dot{\\hat J}^{*T} \\hat J^{*+T} \\dot q_r

    written with ``J^{+T} dq_r = y`` as ``J^T G [z ddx_r + dz dx_r - dJ dq_r - J dJ^T y] +
    dJ^T y``. The damped inverse adds the rate of lambda = lambda(sigma) (``d sigma/dt =
    u_lam^T dJ v_lam``, with (u_lam, v_lam) the singular pair of the sigma lambda follows:
    sigma_min for eq. 22's damping, sigma_1 for the least-squares reference).
    """
    dJt_y = vm(y, dJ)  # dJ^T y, the last term; the bracket follows
    inner = depth_scaled(z_hat, ddx_r) + depth_scaled(dz_hat, dx_r) - mv(dJ, dq_r) - mv(J, dJt_y)
    if lam > 0.0:
        inner = inner - 2.0 * lam * slope * dot(u_lam, mv(dJ, v_lam)) * y
    return vm(mv(G, inner), J) + dJt_y


@kernel
def posture_acceleration(J, G, dnu):
    """The posture option's part of eq. 23: ``(I - J^+ J) d nu/dt`` (dnu (n,) [rad/s^2])."""
    return dnu - vm(mv(G, mv(J, dnu)), J)
