"""The image model with the estimates, as the compiled law evaluates it: eqs. 5-10, 20, 26.

Kernels (:func:`visadapt._numerics.jit.kernel`: plain numpy, compiled from this source by
the ``"numba"`` backend). Layout (N feature points, n joints, n_w = 3M): positions ``A``
(N, n_w), Jacobians ``JA`` (N, n, n_w) with ``d/dt A_k = dq @ JA_k`` and their time derivatives
``dJA`` (N, n, n_w), from :func:`visadapt.regressors.kinematic.feature_kinematics`; the image
model's weights ``cz (n_w,)``, ``cp (2, n_w)``, ``bz``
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

# mv/vm/mm: hand loops when compiled (Numba's @ measured ~15 % slower per Panda step)
from .._numerics.linalg import dot, mv, vm


@kernel
def weights(Ez, ez0, bz_row, bz0, Ep, ep0, a_z, a_perp):
    """The image model's weights ``(cz (n_w,), cp (2, n_w), bz)`` for parameters a_z, a_perp
    (true or estimated): ``cz = Ez a_z + ez0``, ``cp[r] = Ep[r] a_perp + ep0[r]``,
    ``bz = bz_row . a_z + bz0`` (eqs. 6-7: the depth and its Jacobian are linear in a_z)."""
    cz = mv(Ez, a_z) + ez0
    cp = np.empty((2, Ep.shape[1]))
    for r in range(2):
        cp[r] = mv(Ep[r], a_perp) + ep0[r]
    return cz, cp, dot(bz_row, a_z) + bz0


@kernel
def weight_rates(Ez, bz_row, Ep, da_z, da_perp):
    """The rates ``(dcz, dcp, dbz)`` of :func:`weights` due to estimate rates da_z, da_perp
    (the weights are affine in the estimates)."""
    dcp = np.empty((2, Ep.shape[1]))
    for r in range(2):
        dcp[r] = mv(Ep[r], da_perp)
    return mv(Ez, da_z), dcp, dot(bz_row, da_z)


@kernel
def image_jacobian(JA, cz, cp, mid):
    """``J* = J_z_perp - 1/2 (x + x_d) J_z`` (2N, n) [px m/rad] (eq. 20), rows
    ``JA_k @ cp[r] - mid_kr JA_k @ cz`` with ``mid = (x + x_d) / 2``; with estimated weights
    J*^, with weight *rates* the part of d/dt J*^ due to the estimate rates."""
    N = JA.shape[0]
    J = np.empty((2 * N, JA.shape[1]))
    for k in range(N):
        J_z = mv(JA[k], cz)  # J_z,k (eq. 6)
        for r in range(2):
            i = 2 * k + r
            J[i] = mv(JA[k], cp[r]) - mid[i] * J_z  # J_z_perp,k[r] - mid_i J_z,k (eq. 20)
    return J


@kernel
def image_jacobian_rate(JA, dJA, cz, cp, dcz, dcp, mid, dmid):
    """d/dt J*^ (2N, n) along the motion and the estimate rates (the weights' rates dcz, dcp),
    with ``dmid = (dx + dx_d) / 2``; eq. 23 needs it."""
    dJ = image_jacobian(dJA, cz, cp, mid)  # the motion's part
    for k in range(JA.shape[0]):
        J_z, dJ_z = mv(JA[k], cz), mv(JA[k], dcz)
        for r in range(2):
            i = 2 * k + r
            # the estimate rates' part, then d/dt of the midpoint
            dJ[i] = dJ[i] + mv(JA[k], dcp[r]) - mid[i] * dJ_z - dmid[i] * J_z
    return dJ


@kernel
def kinematic_regressors(A, JA, Ez, bz_row, Ep, xi, dx_r, mid):
    """``(Y_z*, Y_perp)``: (2N, m1) and (2N, m2) of eqs. 26 and 10,

    .. math::
        Y_z^*(q, \\xi, x + x_d, \\dot x_r) = Y_z(q, \\dot x_r) + \\tfrac12 \\bar Y_z(q, \\xi, x + x_d),
        \\qquad J^\\perp_z(q) \\xi = J^\\perp_0 \\xi + Y^\\perp_z(q, \\xi) a^\\perp_z

    with xi the joint velocity of the law (dq_r: eqs. 30-31, 39; dq: eqs. 37-38)."""
    N = A.shape[0]
    Y_star = np.empty((2 * N, Ez.shape[1]))
    Y_perp = np.empty((2 * N, Ep.shape[2]))
    for k in range(N):
        dA_xi = vm(xi, JA[k])  # d/dt of the positions along xi (n_w,)
        Y_depth = vm(A[k], Ez) + bz_row  # z_k = z0_k + Y_depth @ a_z (eq. 6)
        Y_rate = vm(dA_xi, Ez)  # J_z,k xi = J0 xi + Y_rate @ a_z (eq. 7)
        for r in range(2):
            i = 2 * k + r
            Y_star[i] = dx_r[i] * Y_depth + mid[i] * Y_rate  # eq. 26
            Y_perp[i] = vm(dA_xi, Ep[r])  # eq. 10
    return Y_star, Y_perp
