"""The image model with the estimates, as the compiled law evaluates it: eqs. 5-10, 20, 26.

Kernels (:func:`visadapt._numerics.jit.kernel`: plain numpy, compiled from this source by
the ``"numba"`` backend). Layout (N feature points, n joints, K = 3M): positions ``A``
(N, K), Jacobians ``JA`` (N, n, K) with ``d/dt A_k = dq @ JA_k`` and their time derivatives
``dJA`` (N, n, K), from :func:`visadapt.regressors.kinematic.feature_kinematics`; the image
model's weights ``cz (K,)``, ``cp (2, K)``, ``bz``
(:meth:`visadapt.regressors.image.ImageRegressor.law_constants`) give for feature k

.. math::
    \\hat z_k = A_k \\hat c_z + \\hat b_z,\\quad \\hat J_{z,k} = JA_k \\hat c_z,\\quad
    \\hat J^\\perp_{z,k}[r] = JA_k \\hat c_p[r]                            (eqs. 5-10)

the same model :class:`visadapt.regressors.image.ImageRegressor` writes out readably
(``tests/test_image_regressors.py`` holds the two equal). Image vectors are stacked per
point, ``[u_1, v_1, u_2, v_2, ...]`` (2N,) [px].

Proof: these are the model's exact expressions; nothing here changes Theorem 1's argument.
"""

from __future__ import annotations

import numpy as np

from .._numerics.jit import kernel
from .._numerics.linalg import axpby, dot, gemv, gevm


@kernel
def weights(Ez, ez0, bz_row, bz0, Ep, ep0, a_z, a_perp):
    """The image model's weights ``(cz (K,), cp (2, K), bz)`` for parameters a_z, a_perp
    (true or estimated): ``cz = Ez a_z + ez0``, ``cp[r] = Ep[r] a_perp + ep0[r]``,
    ``bz = bz_row . a_z + bz0``."""
    cz = ez0.copy()
    gemv(cz, Ez, a_z, 1.0, 1.0)
    cp = ep0.copy()
    gemv(cp[0], Ep[0], a_perp, 1.0, 1.0)
    gemv(cp[1], Ep[1], a_perp, 1.0, 1.0)
    return cz, cp, dot(bz_row, a_z) + bz0


@kernel
def weight_rates(Ez, bz_row, Ep, da_z, da_perp):
    """The rates ``(dcz, dcp, dbz)`` of :func:`weights` due to estimate rates da_z, da_perp
    (the weights are affine in the estimates)."""
    dcz = np.empty(Ez.shape[0])
    gemv(dcz, Ez, da_z, 1.0, 0.0)
    dcp = np.empty((2, Ep.shape[1]))
    gemv(dcp[0], Ep[0], da_perp, 1.0, 0.0)
    gemv(dcp[1], Ep[1], da_perp, 1.0, 0.0)
    return dcz, dcp, dot(bz_row, da_z)


@kernel
def image_jacobian(JA, cz, cp, mid):
    """``J* = J_z_perp - 1/2 (x + x_d) J_z`` (2N, n) [px m/rad] (eq. 20), rows
    ``JA_k @ (cp[r] - mid_kr cz)`` with ``mid = (x + x_d) / 2``; with estimated weights J*^,
    with weight *rates* the part of d/dt J*^ due to the estimate rates."""
    N, n = JA.shape[0], JA.shape[1]
    J = np.empty((2 * N, n))
    Jz = np.empty(n)
    for k in range(N):
        gemv(Jz, JA[k], cz, 1.0, 0.0)  # J_z,k
        for r in range(2):
            row = J[2 * k + r]
            gemv(row, JA[k], cp[r], 1.0, 0.0)  # J_z_perp,k[r]
            axpby(row, 1.0, row, -mid[2 * k + r], Jz)
    return J


@kernel
def image_jacobian_rate(JA, dJA, cz, cp, dcz, dcp, mid, dmid):
    """d/dt J*^ (2N, n) along the motion and the estimate rates (the weights' rates dcz, dcp),
    with ``dmid = (dx + dx_d) / 2``; eq. 23 needs it."""
    dJ = image_jacobian(dJA, cz, cp, mid)  # the motion's part
    n = JA.shape[1]
    Jz, dJz = np.empty(n), np.empty(n)
    for k in range(JA.shape[0]):
        gemv(Jz, JA[k], cz, 1.0, 0.0)
        gemv(dJz, JA[k], dcz, 1.0, 0.0)
        for r in range(2):
            row = dJ[2 * k + r]
            gemv(row, JA[k], dcp[r], 1.0, 1.0)  # the estimate rates' part
            axpby(row, 1.0, row, -mid[2 * k + r], dJz)
            axpby(row, 1.0, row, -dmid[2 * k + r], Jz)  # d/dt of the midpoint
    return dJ


@kernel
def kinematic_regressors(A, JA, Ez, bz_row, Ep, xi, dx_r, mid):
    """``(Y_z*, Y_perp)``: (2N, m1) and (2N, m2) of eqs. 26 and 10,

    .. math::
        Y_z^*(q, \\xi, x + x_d, \\dot x_r) = Y_z(q, \\dot x_r) + \\tfrac12 \\bar Y_z(q, \\xi, x + x_d),
        \\qquad J^\\perp_z(q) \\xi = J^\\perp_0 \\xi + Y^\\perp_z(q, \\xi) a^\\perp_z

    with xi the joint velocity of the law (dq_r: eqs. 30-31, 39; dq: eqs. 37-38)."""
    N, K, m1 = A.shape[0], A.shape[1], Ez.shape[1]
    Y_star = np.empty((2 * N, m1))
    Y_perp = np.empty((2 * N, Ep.shape[2]))
    XJ, in_depth, in_rate = np.empty(K), np.empty(m1), np.empty(m1)
    for k in range(N):
        gevm(XJ, xi, JA[k], 1.0, 0.0)  # d/dt of the positions along xi (K,)
        gevm(in_depth, A[k], Ez, 1.0, 0.0)  # z_k = z0_k + in_depth @ a_z
        axpby(in_depth, 1.0, in_depth, 1.0, bz_row)
        gevm(in_rate, XJ, Ez, 1.0, 0.0)  # J_z,k xi = J0 xi + in_rate @ a_z
        for r in range(2):
            i = 2 * k + r
            axpby(Y_star[i], dx_r[i], in_depth, mid[i], in_rate)
            gevm(Y_perp[i], XJ, Ep[r], 1.0, 0.0)
    return Y_star, Y_perp
