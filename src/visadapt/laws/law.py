"""The paper's laws, each written once: eqs. 20, 22-24, 26, 28-31, 35-39 and robust mode.

Every function here is a :func:`visadapt._numerics.jit.kernel`: plain numpy, run as it is by the
``"numpy"`` backend and compiled from this same source by the ``"numba"`` backend. The
:class:`~visadapt.laws.controller.Controller` makes the Pinocchio calls and calls
:func:`kinematic_stage` (everything up to the joint reference acceleration) and, for the
torque laws, :func:`~visadapt.laws.torque.dynamic_stage` (the torque and the dynamic
adaptation, eqs. 28-29 and 35-36, in :mod:`visadapt.laws.torque`).

Layout (N feature points, n joints, K = 3M): positions ``A`` (N, K), Jacobians ``JA``
(N, n, K) with ``d/dt A_k = dq @ JA_k`` and their time derivatives ``dJA`` (N, n, K), from
:func:`visadapt.regressors.kinematic.feature_kinematics`; the image model's weights
``cz (K,)``, ``cp (2, K)``, ``bz`` (:meth:`visadapt.regressors.image.ImageRegressor.law_constants`)
give for feature k

.. math::
    \\hat z_k = A_k \\hat c_z + \\hat b_z,\\quad \\hat J_{z,k} = JA_k \\hat c_z,\\quad
    \\hat J^\\perp_{z,k}[r] = JA_k \\hat c_p[r]                            (eqs. 5-10)

Image vectors are stacked per point, ``[u_1, v_1, u_2, v_2, ...]`` (2N,) [px].
"""

from __future__ import annotations

import math

import numpy as np

from .._numerics.jit import compiled_as, kernel
from .._numerics.linalg import axpby, dot, gemv, gevm, mm, mv, pack, unpack1, unpack2, unpack3, vm
from ..adaptation.modifications import add_leak, dead_zone_factor, gain_ramp, normalisation
from ..regressors.kinematic import feature_kinematics
from ..regressors.slotine_li import polarised_velocities
from .robust import damping, guard_factor, least_squares_gram

#: entries of :func:`kinematic_constants` (the packed constants of :func:`kinematic_stage`)
(KS_BIGT, KS_VALUES, KS_EZ, KS_EZ0, KS_BZ_ROW, KS_EP, KS_EP0, KS_A_Z0, KS_A_PERP0, KS_GAMMA_Z,
 KS_GAMMA_PERP) = range(11)


def kinematic_constants(*, BigT, values, Ez, ez0, bz_row, Ep, ep0, a_z0, a_perp0, Gamma_z,
                        Gamma_perp) -> tuple[np.ndarray, np.ndarray]:
    """The constant arrays of :func:`kinematic_stage` packed (:func:`visadapt._numerics.linalg.pack`,
    in the order of the ``KS_*`` indices): ``(consts, layout)``. One buffer instead of eleven
    arguments saves about 0.7 us per compiled call."""
    return pack(BigT, values, Ez, ez0, bz_row, Ep, ep0, a_z0, a_perp0, Gamma_z, Gamma_perp)


# -- the image model with the estimates (eqs. 5-10, 20) ----------------------------------------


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


# -- the joint reference (eqs. 22-23) -----------------------------------------------------------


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


# -- kinematic adaptation (eqs. 30-31, 37-38, 39) and robust mode's measures on it -------------


@kernel
def kinematic_rates(Y_star, Y_perp, error, Gamma_z, Gamma_perp):
    """``(da_z, da_perp)``, eqs. 30-31 (xi = dq_r), 37-38 (xi = dq) and 39:

    .. math::
        \\dot{\\hat a}_z = -\\Gamma_z Y_z^{*T} \\Delta x,\\qquad
        \\dot{\\hat a}_z^\\perp = \\Gamma_z^\\perp Y_z^{\\perp T} \\Delta x
    """
    da_z, da_perp = np.empty(Gamma_z.shape[0]), np.empty(Gamma_perp.shape[0])
    gemv(da_z, Gamma_z, vm(error, Y_star), -1.0, 0.0)
    gemv(da_perp, Gamma_perp, vm(error, Y_perp), 1.0, 0.0)
    return da_z, da_perp


@kernel
def robust_kinematic_rates(da_z, da_perp, Y_star, Y_perp, error, ramp, a_z, a_perp, a_z0, a_perp0,
                           y_ref_z, y_ref_perp, sigma_mod, dead_zone, guard_sigma, damping_sigma,
                           sigma, u, v, JA, Ez, bz_row, Ep, mid):
    """Robust mode on the kinematic rates (:mod:`visadapt.laws.robust`), in order:
    gain ramp x dead zone, normalised gradient, sigma-modification, rank guard. Updates
    ``da_z`` and ``da_perp`` in place and returns them."""
    f = ramp * dead_zone_factor(math.sqrt(dot(error, error)), dead_zone)
    da_z *= f * normalisation(Y_star, y_ref_z)
    add_leak(da_z, a_z, a_z0, sigma_mod)
    da_perp *= f * normalisation(Y_perp, y_ref_perp)
    add_leak(da_perp, a_perp, a_perp0, sigma_mod)
    if guard_sigma > 0.0 and sigma < guard_sigma:  # d sigma / dt due to the rates alone
        dcz, dcp, _ = weight_rates(Ez, bz_row, Ep, da_z, da_perp)
        dsigma = dot(u, mv(image_jacobian(JA, dcz, dcp, mid), v))
        g = guard_factor(sigma, dsigma, guard_sigma, 0.5 * min(damping_sigma, guard_sigma))
        da_z *= g
        da_perp *= g
    return da_z, da_perp


# -- one step up to the joint reference acceleration ---------------------------------------------


@kernel
def kinematic_stage(Kr, R_ee, A, JA, dJA, dA, estimates, x, dx, x_d, dx_d, ddx_d, q, dq,
                    posture, t, z_hat_out, J_out, error_out, dq_r_out, ddq_r_out, s_out,
                    rates_out, v_out, consts, layout, indptr, indices, bz0, alpha, with_reference,
                    torque, robust, ramp_tau, ramp_eps, damping_sigma, lam_max, guard_sigma,
                    y_ref_z, y_ref_perp, sigma_mod, ls_rcond, ls_damping, dead_zone, rcond,
                    split_gravity):
    """Eqs. 20, 22, 26 and the kinematic adaptation, and for the torque laws eq. 23.

    Args (what changes at each step first, the controller's constants after ``v_out``):
        Kr, R_ee: the Pinocchio kinematic regressor and end-effector rotation of
            :func:`~visadapt.regressors.kinematic.feature_kinematics` (Kr of size 0: the
            feature kinematics A, JA, dJA, dA are given instead, in the module's layout).
        estimates: the current estimates ``[a_d, a_z, a_perp]`` (p + m1 + m2,) (a_d absent,
            p = 0, for eq. 39): p is their number minus m1 + m2.
        x, dx: measured image points [px] and velocities [px/s] (2N,).
        x_d, dx_d, ddx_d: desired image trajectory [px, px/s, px/s^2] (2N,).
        q: configuration (nq,) (only checked here: the kinematics come with Kr or A);
            dq: joint velocity (n,) [rad/s]; posture: rows nu, d nu/dt, the posture velocity
            and its rate (2, n) ((2, 0): off).
        t: time since the start [s] (robust mode's gain ramp, ``ramp_tau``, ``ramp_eps``:
            :func:`~visadapt.adaptation.modifications.gain_ramp`).
        z_hat_out ... v_out: written: z_hat (N,) [m], J*^ (2N, n), Delta x (2N,), dq_r,
            ddq_r (torque laws), s = dq - dq_r (n,), ``[da_z, da_perp]`` (m1 + m2,) and, for
            the torque laws, the velocities (2, n) of the Pinocchio regressor calls;
            ``rates_out`` is the whole rate vector, of which this writes the kinematic part
            (:func:`~visadapt.regressors.slotine_li.polarised_velocities`).
        consts, layout: :func:`kinematic_constants`: BigT and values (with ``indptr``,
            ``indices``: the constant of :func:`~visadapt.regressors.kinematic.feature_kinematics`),
            Ez, ez0, bz_row, Ep, ep0 (with ``bz0``:
            :class:`~visadapt.regressors.image.LawImageConstants`), the initial estimates
            a_z0, a_perp0 (sigma-modification), the adaptation gains Gamma_z, Gamma_perp.
        alpha: image error gain [1/s].
        with_reference: the kinematic regressors use dq_r (eqs. 30-31, 39), else dq (37-38).
        torque: compute eq. 23 (torque laws).
        robust, damping_sigma ... dead_zone: robust mode
            (:class:`~visadapt.laws.robust.Robustness`); ``ls_damping > 0``: the
            least-squares reference of ``least_squares``
            (:func:`~visadapt.laws.robust.least_squares_gram`; eq. 23 unchanged, exact).
        rcond: Gram-matrix conditioning below which the SVD is used.
        split_gravity: the dynamic regressor's form (for the velocities of its calls).

    Returns:
        ``(sigma_min(J*^), lambda, bad)``: bad is :func:`first_non_finite` of the inputs (-1:
        all finite; otherwise nothing is computed and every output is NaN).
    """
    BigT, values = unpack2(consts, layout, KS_BIGT), unpack1(consts, layout, KS_VALUES)
    Ez, ez0 = unpack2(consts, layout, KS_EZ), unpack1(consts, layout, KS_EZ0)
    bz_row = unpack1(consts, layout, KS_BZ_ROW)
    Ep, ep0 = unpack3(consts, layout, KS_EP), unpack2(consts, layout, KS_EP0)
    a_z0, a_perp0 = unpack1(consts, layout, KS_A_Z0), unpack1(consts, layout, KS_A_PERP0)
    Gamma_z = unpack2(consts, layout, KS_GAMMA_Z)
    Gamma_perp = unpack2(consts, layout, KS_GAMMA_PERP)
    nu, dnu = posture[0], posture[1]
    m1, m2 = Gamma_z.shape[0], Gamma_perp.shape[0]
    p = estimates.shape[0] - m1 - m2
    a_z, a_perp = estimates[p:p + m1], estimates[p + m1:]
    bad = first_non_finite(q, dq, x, dx, x_d, dx_d, ddx_d)
    if bad >= 0:  # nothing is computed from a non-finite input: every output NaN
        for out in (z_hat_out, error_out, dq_r_out, ddq_r_out, s_out, rates_out):
            out[:] = math.nan
        J_out[:] = math.nan
        v_out[:] = math.nan
        return math.nan, 0.0, bad
    if Kr.shape[0] > 0:
        A, JA, dJA, dA = feature_kinematics(Kr, R_ee, BigT, indptr, indices, values,
                                            z_hat_out.shape[0], dq.shape[0], dq, torque)
    cz, cp, bz = weights(Ez, ez0, bz_row, bz0, Ep, ep0, a_z, a_perp)
    error, z_hat = error_out, z_hat_out
    axpby(error, 1.0, x, -1.0, x_d)
    mid = 0.5 * (x + x_d)
    gemv(z_hat, A, cz, 1.0, 0.0)
    z_hat += bz
    J = image_jacobian(JA, cz, cp, mid)
    if ls_damping > 0.0:  # the least-squares reference (2N above the rank of J*^)
        J, G, sigma, lam, slope, u, v = least_squares_gram(J, ls_damping, ls_rcond)
    else:
        G, sigma, lam, slope, u, v = gram_inverse(J, damping_sigma, lam_max, rcond)
    dx_r, y, dq_r = reference_velocity(J, G, z_hat, dx_d, error, alpha, nu)
    Y_star, Y_perp = kinematic_regressors(A, JA, Ez, bz_row, Ep, dq_r if with_reference else dq,
                                          dx_r, mid)
    da_z, da_perp = kinematic_rates(Y_star, Y_perp, error, Gamma_z, Gamma_perp)
    if robust:
        da_z, da_perp = robust_kinematic_rates(
            da_z, da_perp, Y_star, Y_perp, error, gain_ramp(t, ramp_tau, ramp_eps), a_z, a_perp,
            a_z0, a_perp0, y_ref_z,
            y_ref_perp, sigma_mod, dead_zone, guard_sigma, damping_sigma, sigma, u, v, JA, Ez,
            bz_row, Ep, mid)
    J_out[:] = J
    dq_r_out[:] = dq_r
    axpby(s_out, 1.0, dq, -1.0, dq_r)
    rates_out[p:p + m1] = da_z
    rates_out[p + m1:] = da_perp
    if torque:  # eq. 23 with the running estimate rates
        dcz, dcp, dbz = weight_rates(Ez, bz_row, Ep, da_z, da_perp)
        dJ = image_jacobian_rate(JA, dJA, cz, cp, dcz, dcp, mid, 0.5 * (dx + dx_d))
        dz_hat = mv(dA, cz)
        gemv(dz_hat, A, dcz, 1.0, 1.0)
        dz_hat += dbz
        ddx_r = ddx_d - alpha * (dx - dx_d)
        ddq_r_out[:] = reference_acceleration(J, G, y, dq_r, z_hat, dz_hat, dx_r, ddx_r, dJ, lam,
                                              slope, u, v, dnu)
        polarised_velocities(dq, dq_r, split_gravity, v_out)
    return sigma, lam, bad


@kernel
def first_non_finite(q, dq, x, dx, x_d, dx_d, ddx_d):
    """Index (0-6) of the first of the step's inputs holding a NaN or an infinity, or -1."""
    for i, arr in enumerate((q, dq, x, dx, x_d, dx_d, ddx_d)):
        if not np.isfinite(arr).all():
            return i
    return -1


@compiled_as(first_non_finite)
def _first_non_finite_loops(q, dq, x, dx, x_d, dx_d, ddx_d):  # no temporary arrays
    for i, arr in enumerate((q, dq, x, dx, x_d, dx_d, ddx_d)):
        for value in arr:
            if not math.isfinite(value):
                return i
    return -1
