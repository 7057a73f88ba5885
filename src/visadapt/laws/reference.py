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
from .._numerics.linalg import axpby, dot, gemv, gevm, mm, mv, vm
from .robust import damping


@kernel
def gram_inverse(J, damping_sigma, lam_max, rcond):
    """``G = (J J^T + lambda^2 I)^-1`` of a wide J (2N, n), sigma_min(J) and its singular pair.

    sigma_min^2 is the smallest eigenvalue of ``J J^T`` (closed form for one point); below
    ``rcond`` (``lambda_min < rcond lambda_max``) the SVD of J is used, which does not square
    the condition number. lambda is robust mode's damping (:func:`robust.damping`, 0 when
    ``damping_sigma <= 0``).

    Returns:
        ``(G, sigma_min, lambda, dlambda/dsigma, u_min, v_min)`` with ``J v = sigma u``.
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
            u = np.empty(2)
            if n1 >= n2:
                u[0], u[1] = c1[0] / n1, c1[1] / n1
            else:
                u[0], u[1] = c2[0] / n2, c2[1] / n2
            v = np.empty(J.shape[1])
            gevm(v, u, J, 1.0 / sigma, 0.0)
            return G, sigma, lam, slope, u, v
    elif rows > 2:
        w, V = np.linalg.eigh(JJt)
        if w[0] > rcond * w[-1]:
            sigma = math.sqrt(w[0])
            lam, slope = damping(sigma, damping_sigma, lam_max)
            G[:] = mm(V / (w + lam * lam), V.T)
            u = np.ascontiguousarray(V[:, 0])
            v = np.empty(J.shape[1])
            gevm(v, u, J, 1.0 / sigma, 0.0)
            return G, sigma, lam, slope, u, v
    U, S, Vt = np.linalg.svd(J, full_matrices=False)  # near rank loss: the accurate route
    sigma = S[-1]
    lam, slope = damping(sigma, damping_sigma, lam_max)
    G[:] = mm(U / (S * S + lam * lam), U.T)
    return G, sigma, lam, slope, np.ascontiguousarray(U[:, -1]), np.ascontiguousarray(Vt[-1])


@kernel
def depth_weighted(z, v, dz, dv):
    """``z_k v_i + dz_k dv_i`` on each image row i of point k (2N,): the depths (and their
    rates) times image-space vectors, as eqs. 22-23 need them (``dz`` of size 0: the first
    term only)."""
    out = np.empty(v.shape[0])
    both = dz.shape[0] > 0
    for i in range(v.shape[0]):
        out[i] = z[i // 2] * v[i] + (dz[i // 2] * dv[i] if both else 0.0)
    return out


@kernel
def reference_velocity(J, G, z_hat, dx_d, error, alpha, nu):
    """eq. 22: ``dx_r = dx_d - alpha Delta x``, ``dq_r = J*^+ z_hat dx_r`` [rad/s].

    ``J*^+ = J^T G`` (the damped inverse in robust mode). With the posture option
    (``nu`` (n,), size 0 when off) ``dq_r`` gains ``(I - J^+ J) nu``, which leaves
    ``J*^ dq_r = z_hat dx_r`` (eqs. 26-27) unchanged.

    Returns:
        ``(dx_r, y, dq_r)`` with ``dq_r = J^T y (+ nu)``: y is what eq. 23 needs again.
    """
    dx_r = dx_d - alpha * error
    y = np.empty(J.shape[0])
    gemv(y, G, depth_weighted(z_hat, dx_r, z_hat[:0], dx_r), 1.0, 0.0)
    if nu.shape[0] == 0:
        dq_r = np.empty(J.shape[1])
        gevm(dq_r, y, J, 1.0, 0.0)
        return dx_r, y, dq_r
    gemv(y, G, mv(J, nu), -1.0, 1.0)  # J^T (y - G J nu) + nu
    dq_r = nu.copy()
    gevm(dq_r, y, J, 1.0, 1.0)
    return dx_r, y, dq_r


@kernel
def reference_acceleration(J, G, y, dq_r, z_hat, dz_hat, dx_r, ddx_r, dJ, lam, slope, u, v, dnu):
    """eq. 23, the joint reference acceleration [rad/s^2], exact with the estimate rates:

    .. math::
        \\ddot q_r = \\hat J^{*+}[\\hat z \\ddot x_r + \\dot{\\hat z} \\dot x_r - \\dot{\\hat J}^* \\dot q_r]
                   + (I - \\hat J^{*+} \\hat J^*) \\dot{\\hat J}^{*T} \\hat J^{*+T} \\dot q_r

    written with ``J^{+T} dq_r = y`` as ``J^T G [v' - dJ dq_r - J dJ^T y] + dJ^T y``. The
    damped inverse adds the rate of lambda (``d sigma/dt = u^T dJ v``); the posture option
    adds ``(I - J^+ J) d nu/dt`` (``dnu`` size 0 when off).
    """
    ddq_r = vm(y, dJ)  # dJ^T y, the last term; the bracket follows
    inner = depth_weighted(z_hat, ddx_r, dz_hat, dx_r)
    gemv(inner, dJ, dq_r, -1.0, 1.0)
    gemv(inner, J, ddq_r, -1.0, 1.0)
    if lam > 0.0:
        axpby(inner, 1.0, inner, -2.0 * lam * slope * dot(u, mv(dJ, v)), y)
    gevm(ddq_r, mv(G, inner), J, 1.0, 1.0)
    if dnu.shape[0] > 0:
        axpby(ddq_r, 1.0, ddq_r, 1.0, dnu)
        gevm(ddq_r, mv(G, mv(J, dnu)), J, -1.0, 1.0)
    return ddq_r
