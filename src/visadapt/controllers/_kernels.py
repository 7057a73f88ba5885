"""Optional compiled kernels (Numba) of the controllers' fused hot path.

Why they exist: a Panda step needs about 10 µs of Pinocchio, and the fused numpy path
(:meth:`visadapt.controllers.base.Controller._step_fused`) spends most of its time in the
fixed cost of about 70 small numpy calls (0.5-1.5 µs each, whatever the array size: the
arrays have 2-80 entries). The same arithmetic, written as loops and compiled, costs a few
µs. These kernels compute exactly the quantities of the numpy fused path, in the same
layouts (flat index ``column * 3 + xyz``, see
:meth:`visadapt.regressors.kinematic.KinematicRegressor.fused`); the Python caller keeps
everything that is a policy (robust mode's damping, ramp, normalisation, leakage, rank guard,
a subclass's feedback) and every Pinocchio call.

Used when Numba is importable and ``VISADAPT_NUMBA`` is not ``0``; :data:`AVAILABLE` says
whether they are. Compiled on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import os

import numpy as np

try:  # pragma: no cover - exercised only where numba is installed
    if os.environ.get("VISADAPT_NUMBA", "1").strip().lower() in ("0", "false", "no", "off"):
        raise ImportError("disabled by VISADAPT_NUMBA")
    import numba as _nb

    AVAILABLE = True
except ImportError:  # pragma: no cover
    _nb = None
    AVAILABLE = False

__all__ = ["AVAILABLE", "kinematics", "jacobian", "rates", "accel", "torque"]


def _jit(fn):
    if _nb is None:
        return fn
    return _nb.njit(cache=True, nogil=True, error_model="numpy")(fn)


# -- kinematics: A, JA, dJA, dA (transposed layout, see KinematicRegressor.fused) -----------


@_jit
def kinematics(Kr, Ree, coef, start, alocal, dq, with_rate, N, m, M, R, V, axes, JJ, A, dA):
    """Positions A (N, K), JJ = [JA | dJA] (N, m, 2K) and dA = JA dq (N, K).

    Kr: ``computeJointKinematicRegressor`` (6, 6 nj) (blocks R_parent(j) R0_j); Ree: world
    rotation of the end-effector joint; coef (nb, 3, M): per block ``R0^T columns`` (chain)
    or ``columns`` (features); start (nb,): column of the block in Kr (-1: Ree); alocal
    (m, 3): joint axes in their frames. R (nb, 3, 3), V (nb, M, 3), axes (m, 3): scratch.
    """
    nb = m + N
    K = 3 * M
    for b in range(nb):
        s0 = start[b]
        for a in range(3):
            for c in range(3):
                R[b, a, c] = Ree[a, c] if s0 < 0 else Kr[a, s0 + c]
        for mm in range(M):
            for a in range(3):
                V[b, mm, a] = (R[b, a, 0] * coef[b, 0, mm] + R[b, a, 1] * coef[b, 1, mm]
                               + R[b, a, 2] * coef[b, 2, mm])
    for i in range(m):
        for a in range(3):
            axes[i, a] = (R[i, a, 0] * alocal[i, 0] + R[i, a, 1] * alocal[i, 1]
                          + R[i, a, 2] * alocal[i, 2])
    # L_{k,i} = sum_{b > i} V_b + V_f(k); JA_i = axis_i x L_i; A_k = sum_b V_b + V_f(k)
    for k in range(N):
        f = m + k
        for mm in range(M):
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            for i in range(m - 1, -1, -1):
                l0 = s0 + V[f, mm, 0]
                l1 = s1 + V[f, mm, 1]
                l2 = s2 + V[f, mm, 2]
                x0, x1, x2 = axes[i, 0], axes[i, 1], axes[i, 2]
                o = mm * 3
                JJ[k, i, o] = x1 * l2 - x2 * l1
                JJ[k, i, o + 1] = x2 * l0 - x0 * l2
                JJ[k, i, o + 2] = x0 * l1 - x1 * l0
                s0 += V[i, mm, 0]
                s1 += V[i, mm, 1]
                s2 += V[i, mm, 2]
            A[k, mm * 3] = s0 + V[f, mm, 0]
            A[k, mm * 3 + 1] = s1 + V[f, mm, 1]
            A[k, mm * 3 + 2] = s2 + V[f, mm, 2]
    if not with_rate:
        return
    # dJA_i = omega_i x JA_i + axis_i x U_i, U_i = sum_{j > i} dq_j JA_j, omega_i = sum_{j<=i}
    for k in range(N):
        for r in range(K):
            dA[k, r] = 0.0
        for i in range(m - 1, -1, -1):  # dA holds U_i while i goes down
            x0, x1, x2 = axes[i, 0], axes[i, 1], axes[i, 2]
            for mm in range(M):
                o = mm * 3
                u0, u1, u2 = dA[k, o], dA[k, o + 1], dA[k, o + 2]
                JJ[k, i, K + o] = x1 * u2 - x2 * u1
                JJ[k, i, K + o + 1] = x2 * u0 - x0 * u2
                JJ[k, i, K + o + 2] = x0 * u1 - x1 * u0
            for r in range(K):
                dA[k, r] += dq[i] * JJ[k, i, r]
    w0 = 0.0
    w1 = 0.0
    w2 = 0.0
    for i in range(m):
        w0 += dq[i] * axes[i, 0]
        w1 += dq[i] * axes[i, 1]
        w2 += dq[i] * axes[i, 2]
        for k in range(N):
            for mm in range(M):
                o = mm * 3
                j0, j1, j2 = JJ[k, i, o], JJ[k, i, o + 1], JJ[k, i, o + 2]
                JJ[k, i, K + o] += w1 * j2 - w2 * j1
                JJ[k, i, K + o + 1] += w2 * j0 - w0 * j2
                JJ[k, i, K + o + 2] += w0 * j1 - w1 * j0


@_jit
def front(Kr, Ree, coef, start, alocal, dq, with_rate, N, m, M, R, V, axes, JJ, A, dA, E, e0,
          est_kin, x, x_d, c, z_hat, mid, WW, J, G):
    """:func:`kinematics` then :func:`jacobian` (one call)."""
    kinematics(Kr, Ree, coef, start, alocal, dq, with_rate, N, m, M, R, V, axes, JJ, A, dA)
    jacobian(JJ, A, E, e0, est_kin, x, x_d, N, m, 3 * M, c, z_hat, mid, WW, J, G)


# -- J*^ and its Gram matrix ------------------------------------------------------------------


@_jit
def jacobian(JJ, A, E, e0, est_kin, x, x_d, N, n, K, c, z_hat, mid, WW, J, G):
    """c = E est + e0; z_hat; mid = (x + x_d)/2; W = cp - mid cz into WW[..., K:];
    J*^ (2N, n) = W_k JA_k^T; G = J J^T."""
    nr, nc = E.shape
    for r in range(nr):
        acc = e0[r]
        for j in range(nc):
            acc += E[r, j] * est_kin[j]
        c[r] = acc
    K3 = 3 * K
    for k in range(N):
        acc = c[K3]
        for r in range(K):
            acc += A[k, r] * c[r]
        z_hat[k] = acc
        for rr in range(2):
            mk = 0.5 * (x[2 * k + rr] + x_d[2 * k + rr])
            mid[2 * k + rr] = mk
            base = K + rr * K
            for r in range(K):
                WW[k, rr, K + r] = c[base + r] - mk * c[r]
            for i in range(n):
                acc = 0.0
                for r in range(K):
                    acc += WW[k, rr, K + r] * JJ[k, i, r]
                J[2 * k + rr, i] = acc
    rows = 2 * N
    for a in range(rows):
        for b in range(a, rows):
            acc = 0.0
            for i in range(n):
                acc += J[a, i] * J[b, i]
            G[a, b] = acc
            G[b, a] = acc


# -- eq. 22 and the kinematic adaptation ------------------------------------------------------


@_jit
def rates(J, Ginv, JJ, A, dA, use_dA, z_hat, x, x_d, dx_d, mid, dq, alpha, adapt_ref, Gk,
          N, n, K, need_Y, CzY, bzY, CpY, dx_r, y, dq_r, error, XJ, uw, kr, Y_star, Y_perp):
    """y = Ginv z_hat dx_r, dq_r = J^T y (eq. 22); kr = Gk [u; w; c1] (eqs. 30-31/37-38);
    with need_Y also the regressors Y_z* (2N, m1) and Y_perp (2N, m2)."""
    R2 = 2 * N
    for r in range(R2):
        error[r] = x[r] - x_d[r]
        dx_r[r] = dx_d[r] - alpha * error[r]
    for a in range(R2):
        acc = 0.0
        for b in range(R2):
            acc += Ginv[a, b] * (z_hat[b // 2] * dx_r[b])
        y[a] = acc
    for i in range(n):
        acc = 0.0
        for r in range(R2):
            acc += J[r, i] * y[r]
        dq_r[i] = acc
    if use_dA:
        for k in range(N):
            for r in range(K):
                XJ[k, r] = dA[k, r]
    else:
        for k in range(N):
            for r in range(K):
                XJ[k, r] = 0.0
            for i in range(n):
                xi = dq_r[i] if adapt_ref else dq[i]
                for r in range(K):
                    XJ[k, r] += xi * JJ[k, i, r]
    c1 = 0.0
    for r in range(3 * K + 1):
        uw[r] = 0.0
    for k in range(N):
        e0, e1 = error[2 * k], error[2 * k + 1]
        a1 = e0 * dx_r[2 * k] + e1 * dx_r[2 * k + 1]
        a2 = e0 * mid[2 * k] + e1 * mid[2 * k + 1]
        c1 += a1
        for r in range(K):
            uw[r] += a1 * A[k, r] + a2 * XJ[k, r]
            uw[K + r] += e0 * XJ[k, r]
            uw[2 * K + r] += e1 * XJ[k, r]
    uw[3 * K] = c1
    nr, nc = Gk.shape
    for a in range(nr):
        acc = 0.0
        for b in range(nc):
            acc += Gk[a, b] * uw[b]
        kr[a] = acc
    if need_Y:
        m1 = CzY.shape[1]
        m2 = Y_perp.shape[1]
        for k in range(N):
            for s in range(m1):
                pa = bzY[s]
                pb = 0.0
                for r in range(K):
                    pa += A[k, r] * CzY[r, s]
                    pb += XJ[k, r] * CzY[r, s]
                for rr in range(2):
                    Y_star[2 * k + rr, s] = dx_r[2 * k + rr] * pa + mid[2 * k + rr] * pb
            for rr in range(2):
                for s in range(m2):
                    acc = 0.0
                    for r in range(K):
                        acc += XJ[k, r] * CpY[r, rr * m2 + s]
                    Y_perp[2 * k + rr, s] = acc


# -- eq. 23 -----------------------------------------------------------------------------------


@_jit
def accel(kr, scale_z, scale_p, m1, E, c, JJ, A, dA, WW, J, Ginv, y, z_hat, dx_r, mid, dx,
          dx_d, ddx_d, dq, dq_r, alpha, N, n, K, k1, k2, dc, dJ, inner, dJty, ddq_r, s, v1, v2):
    """Scale the kinematic rates, then d/dt J*^ and d/dt z_hat with them, ddq_r (eq. 23,
    undamped inverse), s = dq - dq_r and the regressor velocities v1 = k1 (dq + dq_r),
    v2 = k2 (dq - dq_r)."""
    nk = kr.shape[0]
    for a in range(nk):
        kr[a] *= scale_z if a < m1 else scale_p
    nr = E.shape[0]
    for r in range(nr):
        acc = 0.0
        for j in range(nk):
            acc += E[r, j] * kr[j]
        dc[r] = acc
    R2 = 2 * N
    K3 = 3 * K
    for k in range(N):
        for rr in range(2):
            dm = 0.5 * (dx[2 * k + rr] + dx_d[2 * k + rr])
            mk = mid[2 * k + rr]
            base = K + rr * K
            for r in range(K):
                WW[k, rr, r] = dc[base + r] - dm * c[r] - mk * dc[r]
            for i in range(n):
                acc = 0.0
                for r in range(K):
                    acc += WW[k, rr, r] * JJ[k, i, r] + WW[k, rr, K + r] * JJ[k, i, K + r]
                dJ[2 * k + rr, i] = acc
    for i in range(n):
        acc = 0.0
        for r in range(R2):
            acc += dJ[r, i] * y[r]
        dJty[i] = acc
    for k in range(N):
        dz = dc[K3]
        for r in range(K):
            dz += dA[k, r] * c[r] + A[k, r] * dc[r]
        for rr in range(2):
            j = 2 * k + rr
            ddx_r = ddx_d[j] - alpha * (dx[j] - dx_d[j])
            acc = z_hat[k] * ddx_r + dz * dx_r[j]
            for i in range(n):
                acc -= dJ[j, i] * dq_r[i] + J[j, i] * dJty[i]
            inner[j] = acc
    for i in range(n):
        acc = dJty[i]
        for a in range(R2):
            g = 0.0
            for b in range(R2):
                g += Ginv[a, b] * inner[b]
            acc += J[a, i] * g
        ddq_r[i] = acc
        s[i] = dq[i] - dq_r[i]
        v1[i] = k1 * (dq[i] + dq_r[i])
        v2[i] = k2 * (dq[i] - dq_r[i])


# -- torque and dynamic adaptation ------------------------------------------------------------


@_jit
def torque(Y1, Y2, Y3, split, coords, kept, T, pi0, has_offset, a_d, s, fb_kind, Kmat, J, K1,
           neg_Gd, kr, full, Y, tau, rates_out):
    """Y_d from the regressor calls (two-call form, or split gravity [Y1 - Y2 | Y3]), in
    full / base (``kept`` columns) / user (``full @ T``) coordinates; tau = feedback + Y_d a_d
    (+ known torque), rates = [-Gamma_d Y_d^T s, kr]. fb_kind 1: -K s; 2: -J^T K1 J s;
    0: none (the caller adds it). Returns False when the regressor is not finite."""
    n, nf = full.shape
    h = nf // 2
    for i in range(n):
        for j in range(nf):
            if split:
                v = Y1[i, j] - Y2[i, j] if j < h else Y3[i, j - h]
            else:
                v = 2.0 * Y1[i, j] - Y2[i, j]
            full[i, j] = v
    total = 0.0
    for i in range(n):
        for j in range(nf):
            total += full[i, j]
    if not np.isfinite(total):
        return False
    p = Y.shape[1]
    for i in range(n):
        for a in range(p):
            if coords == 0:
                Y[i, a] = full[i, a]
            elif coords == 1:
                Y[i, a] = full[i, kept[a]]
            else:
                acc = 0.0
                for j in range(nf):
                    acc += full[i, j] * T[j, a]
                Y[i, a] = acc
    for i in range(n):
        acc = 0.0
        for a in range(p):
            acc += Y[i, a] * a_d[a]
        if has_offset:
            for j in range(nf):
                acc += full[i, j] * pi0[j]
        if fb_kind == 1:
            for j in range(n):
                acc -= Kmat[i, j] * s[j]
        tau[i] = acc
    if fb_kind == 2:
        R2 = J.shape[0]
        for a in range(R2):
            js = 0.0
            for j in range(n):
                js += J[a, j] * s[j]
            for b in range(R2):
                g = K1[b, a] * js
                for i in range(n):
                    tau[i] -= J[b, i] * g
    ys = np.empty(p)
    for b in range(p):
        acc = 0.0
        for i in range(n):
            acc += Y[i, b] * s[i]
        ys[b] = acc
    for a in range(p):
        acc = 0.0
        for b in range(p):
            acc += neg_Gd[a, b] * ys[b]
        rates_out[a] = acc
    for a in range(kr.shape[0]):
        rates_out[p + a] = kr[a]
    return True
