"""Optional compiled kernels (Numba) of the controllers' fused hot path.

Why they exist: a Panda step needs about 10 µs of Pinocchio, and the fused numpy path
(:meth:`visadapt.controllers.base.Controller._step_fused`) spends most of its time in the
fixed cost of about 70 small numpy calls (0.5-1.5 µs each whatever the size: the arrays have
2-80 entries). The same arithmetic, written as loops and compiled, costs a few µs. These
kernels compute exactly the quantities of the numpy fused path, in its layouts (flat index
``column * 3 + xyz``, :meth:`visadapt.regressors.kinematic.KinematicRegressor.fused`); the
Python caller keeps every Pinocchio call and every policy (robust mode's thresholds, damping,
ramp, rank guard, a subclass's feedback), see :meth:`Controller._step_compiled`.

Three calls per step: :func:`front` (kinematics, J*^, its Gram inverse), :func:`middle`
(eq. 22, the kinematic adaptation, eq. 23, the regressor velocities) and :func:`torque`
(Y_d from the Pinocchio regressors, the torque, the dynamic adaptation). Their constants and
scratch arrays travel packed in three flat arrays (``ints``, ``consts``, ``work``; offsets in
``ints``, see :class:`Layout`) because a call costs about 50 ns per argument.

Used when Numba is importable and ``VISADAPT_NUMBA`` is not ``0``; :data:`AVAILABLE` says
whether they are. Compiled on first use and cached on disk (``cache=True``); without Numba
these functions are plain (slow) Python and are not used.
"""

from __future__ import annotations

import importlib.util
import os

import numpy as np

#: Numba installed and not disabled by VISADAPT_NUMBA=0. Numba itself is imported lazily, by
#: :func:`load`, the first time a controller or simulator builds a compiled path, so that
#: ``import visadapt`` stays light.
AVAILABLE = (
    os.environ.get("VISADAPT_NUMBA", "1").strip().lower() not in ("0", "false", "no", "off")
    and importlib.util.find_spec("numba") is not None
)
_REGISTRY: list[tuple[dict, str]] = []
_LOADED = False

__all__ = ["AVAILABLE", "Layout", "front", "middle", "torque"]

# -- packed layout: header of ``ints`` ------------------------------------------------------
H_N, H_n, H_M, H_K, H_m1, H_m2, H_p, H_nf = 0, 1, 2, 3, 4, 5, 6, 7
H_FLAGS = 8  # bits: 1 torque law, 2 adapts with dq_r, 4 split gravity, 8 user offset,
#               16 / 32 / 64: Gamma_z / Gamma_perp / Gamma_d diagonal
H_COORDS = 9  # 0 full, 1 base (kept columns), 2 user (full @ T)
H_FB = 10  # feedback 0: caller's, 1: -K s, 2: -J^T K1 J s, 3: 2 and -D s (null-space damping)
H_NORM = 11  # normalised gradient 0: off, 1: in the kernel, 2: by the caller (Y_z*, Y_perp)
H_OFF = 16  # offsets follow, in the orders below

CONSTS = ("Ev", "e0", "Gz", "Gp", "coef", "alocal", "Kmat", "K1", "negGd", "T", "pi0")
WORK = ("R", "V", "axes", "JJ", "A", "dA", "c", "mid", "WW", "J", "G", "Ginv", "dx_r", "y",
        "XJ", "uw", "Ys", "Yp", "dc", "dJ", "inner", "dJty", "v1", "v2", "zero", "full", "Y",
        "ys", "tk")
INTS = ("start", "kept", "Ecol", "Erow", "aptr", "acol", "rptr", "rcol", "bptr", "bcol")
_C = {n: H_OFF + i for i, n in enumerate(CONSTS)}
_W = {n: H_OFF + len(CONSTS) + i for i, n in enumerate(WORK)}
_I = {n: H_OFF + len(CONSTS) + len(WORK) + i for i, n in enumerate(INTS)}
(C_Ev, C_e0, C_Gz, C_Gp, C_coef, C_alocal, C_Kmat, C_K1, C_negGd, C_T,
 C_pi0) = (_C[n] for n in CONSTS)
(W_R, W_V, W_axes, W_JJ, W_A, W_dA, W_c, W_mid, W_WW, W_J, W_G, W_Ginv, W_dx_r, W_y, W_XJ,
 W_uw, W_Ys, W_Yp, W_dc, W_dJ, W_inner, W_dJty, W_v1, W_v2, W_zero, W_full, W_Y,
 W_ys, W_tk) = (_W[n] for n in WORK)
I_start, I_kept, I_Ecol, I_Erow = _I["start"], _I["kept"], _I["Ecol"], _I["Erow"]
I_aptr, I_acol, I_rptr, I_rcol = _I["aptr"], _I["acol"], _I["rptr"], _I["rcol"]
I_bptr, I_bcol = _I["bptr"], _I["bcol"]


def active_columns(coef: np.ndarray, n_chain: int, n_points: int):
    """Sparsity of the theta columns: (aptr, acol) the columns that can be nonzero for each
    feature point (its own block's and the chain's), (rptr, rcol) the same as flat indices
    ``column * 3 + xyz``, (bptr, bcol) the columns each block enters. Everything else is zero
    for every q, so the kernels skip it and the cost grows linearly with the points."""
    nb = coef.shape[0]
    used = [np.flatnonzero(np.abs(coef[b]).sum(axis=0) != 0.0) for b in range(nb)]
    chain = set().union(*[set(u.tolist()) for u in used[:n_chain]]) if n_chain else set()
    per_point = [sorted(chain | set(used[n_chain + k].tolist())) for k in range(n_points)]

    def csr(lists):
        ptr = np.cumsum([0] + [len(v) for v in lists]).astype(np.int64)
        col = np.array([c for v in lists for c in v], dtype=np.int64)
        return ptr, col

    aptr, acol = csr(per_point)
    rptr, rcol = csr([[3 * c + a for c in v for a in range(3)] for v in per_point])
    bptr, bcol = csr([u.tolist() for u in used])
    return aptr, acol, rptr, rcol, bptr, bcol


def sparse_columns(E: np.ndarray):
    """CSC form of E: (column pointers, row indices, values). E (the map from the estimates
    to the weights c) has a few nonzeros per column: one theta column and the camera rows."""
    cols, rows, vals = [0], [], []
    for j in range(E.shape[1]):
        nz = np.flatnonzero(E[:, j])
        rows.extend(nz.tolist())
        vals.extend(E[nz, j].tolist())
        cols.append(len(rows))
    return (np.array(cols, dtype=np.int64), np.array(rows, dtype=np.int64),
            np.array(vals, dtype=float))


class Layout:
    """Packs named arrays into ``ints``, ``consts`` and ``work`` and gives views of them."""

    def __init__(self, header: dict, consts: dict, work_shapes: dict, int_arrays: dict):
        n_head = H_OFF + len(CONSTS) + len(WORK) + len(INTS)
        ints_tail = [np.asarray(int_arrays[n], dtype=np.int64).ravel() for n in INTS]
        self.ints = np.zeros(n_head + sum(a.size for a in ints_tail), dtype=np.int64)
        for key, value in header.items():
            self.ints[key] = int(value)
        o = n_head
        for n, a in zip(INTS, ints_tail, strict=True):
            self.ints[_I[n]] = o
            self.ints[o:o + a.size] = a
            o += a.size
        flat = [np.ascontiguousarray(consts[n], dtype=float).ravel() for n in CONSTS]
        self.consts = np.zeros(sum(a.size for a in flat) + 1)
        o = 0
        for n, a in zip(CONSTS, flat, strict=True):
            self.ints[_C[n]] = o
            self.consts[o:o + a.size] = a
            o += a.size
        self._shapes = {n: tuple(work_shapes[n]) for n in WORK}
        sizes = [int(np.prod(self._shapes[n])) for n in WORK]
        self.work = np.zeros(sum(sizes) + 1)
        o = 0
        for n, sz in zip(WORK, sizes, strict=True):
            self.ints[_W[n]] = o
            o += sz

    def view(self, name: str) -> np.ndarray:
        """A view of work array ``name`` (shared with the kernels)."""
        o = int(self.ints[_W[name]])
        shape = self._shapes[name]
        return self.work[o:o + int(np.prod(shape))].reshape(shape)


def _jit(fn):
    """Mark ``fn`` for compilation by :func:`load` (until then it is plain Python)."""
    _REGISTRY.append((fn.__globals__, fn.__name__))
    return fn


def load() -> bool:
    """Compile (or load from the on-disk cache) every marked kernel; returns AVAILABLE.

    Rebinds the module globals, so kernels calling kernels and callers looking them up as
    ``_kernels.front`` get the compiled dispatchers.
    """
    global _LOADED
    if _LOADED or not AVAILABLE:
        return AVAILABLE
    import numba

    for namespace, name in _REGISTRY:
        namespace[name] = numba.njit(cache=True, nogil=True, error_model="numpy")(namespace[name])
    _LOADED = True
    return True


# -- front: kinematics, J*^, (J J^T)^-1 -------------------------------------------------------
# Loops are ordered so that the innermost one runs over independent outputs (axpy form):
# without fastmath, LLVM keeps every floating-point reduction in order, so a dot product
# costs one add latency per term while an axpy vectorises.


@_jit
def _sparse_apply(ints, consts, vec, out, n_rows, add_to):
    """out (+)= E vec with E in CSC form (ints Ecol/Erow, consts Ev)."""
    if not add_to:
        for r in range(n_rows):
            out[r] = 0.0
    col = ints[ints[I_Ecol]:]
    row = ints[ints[I_Erow]:]
    val = consts[ints[C_Ev]:]
    nc = ints[H_m1] + ints[H_m2]
    for j in range(nc):
        vj = vec[j]
        if vj != 0.0:
            for idx in range(col[j], col[j + 1]):
                out[row[idx]] += val[idx] * vj


@_jit
def front(ints, consts, work, Kr, Ree, q, dq, x, x_d, est_kin, z_hat, rcond):
    """Kinematics (A, JA, dJA, dA), the weights c = E est + e0, z_hat, J*^, G = J J^T and
    (J J^T)^-1 (closed form for one point, eigh otherwise, the SVD near rank loss, as
    gram_inverse). Returns sigma_min (>= 0), or -2 for non-finite q, dq or x."""
    N, n, M, K = ints[H_N], ints[H_n], ints[H_M], ints[H_K]
    with_rate = (ints[H_FLAGS] & 1) != 0
    m = n
    nb = m + N
    fin = 0.0
    for i in range(q.shape[0]):
        fin += q[i] * 0.0
    for i in range(n):
        fin += dq[i] * 0.0
    for i in range(2 * N):
        fin += x[i] * 0.0
    if fin != 0.0:  # NaN or inf somewhere
        return -2.0
    start = ints[ints[I_start]:ints[I_start] + nb]
    coef = consts[ints[C_coef]:ints[C_coef] + nb * 3 * M].reshape((nb, 3, M))
    alocal = consts[ints[C_alocal]:ints[C_alocal] + m * 3].reshape((m, 3))
    R = work[ints[W_R]:ints[W_R] + nb * 9].reshape((nb, 3, 3))
    V = work[ints[W_V]:ints[W_V] + nb * M * 3].reshape((nb, M, 3))
    axes = work[ints[W_axes]:ints[W_axes] + m * 3].reshape((m, 3))
    JJ = work[ints[W_JJ]:ints[W_JJ] + N * m * 2 * K].reshape((N, m, 2 * K))
    A = work[ints[W_A]:ints[W_A] + N * K].reshape((N, K))
    dA = work[ints[W_dA]:ints[W_dA] + N * K].reshape((N, K))
    aptr = ints[ints[I_aptr]:]
    acol = ints[ints[I_acol]:]
    rptr = ints[ints[I_rptr]:]
    rcol = ints[ints[I_rcol]:]
    bptr = ints[ints[I_bptr]:]
    bcol = ints[ints[I_bcol]:]
    for b in range(nb):
        s0 = start[b]
        for a in range(3):
            for cc in range(3):
                R[b, a, cc] = Ree[a, cc] if s0 < 0 else Kr[a, s0 + cc]
        for t in range(bptr[b], bptr[b + 1]):
            mm = bcol[t]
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
        for t in range(aptr[k], aptr[k + 1]):
            mm = acol[t]
            o = mm * 3
            s0 = 0.0
            s1 = 0.0
            s2 = 0.0
            for i in range(m - 1, -1, -1):
                l0 = s0 + V[f, mm, 0]
                l1 = s1 + V[f, mm, 1]
                l2 = s2 + V[f, mm, 2]
                x0, x1, x2 = axes[i, 0], axes[i, 1], axes[i, 2]
                JJ[k, i, o] = x1 * l2 - x2 * l1
                JJ[k, i, o + 1] = x2 * l0 - x0 * l2
                JJ[k, i, o + 2] = x0 * l1 - x1 * l0
                s0 += V[i, mm, 0]
                s1 += V[i, mm, 1]
                s2 += V[i, mm, 2]
            A[k, o] = s0 + V[f, mm, 0]
            A[k, o + 1] = s1 + V[f, mm, 1]
            A[k, o + 2] = s2 + V[f, mm, 2]
    if with_rate:
        # dJA_i = omega_i x JA_i + axis_i x U_i, U_i = sum_{j > i} dq_j JA_j,
        # omega_i = sum_{j <= i} dq_j axis_j; dA = sum_j dq_j JA_j
        for k in range(N):
            for t in range(rptr[k], rptr[k + 1]):
                dA[k, rcol[t]] = 0.0
            for i in range(m - 1, -1, -1):  # dA holds U_i here
                x0, x1, x2 = axes[i, 0], axes[i, 1], axes[i, 2]
                for t in range(aptr[k], aptr[k + 1]):
                    o = acol[t] * 3
                    u0, u1, u2 = dA[k, o], dA[k, o + 1], dA[k, o + 2]
                    JJ[k, i, K + o] = x1 * u2 - x2 * u1
                    JJ[k, i, K + o + 1] = x2 * u0 - x0 * u2
                    JJ[k, i, K + o + 2] = x0 * u1 - x1 * u0
                dqi = dq[i]
                for t in range(rptr[k], rptr[k + 1]):
                    r = rcol[t]
                    dA[k, r] += dqi * JJ[k, i, r]
        w0 = 0.0
        w1 = 0.0
        w2 = 0.0
        for i in range(m):
            w0 += dq[i] * axes[i, 0]
            w1 += dq[i] * axes[i, 1]
            w2 += dq[i] * axes[i, 2]
            for k in range(N):
                for t in range(aptr[k], aptr[k + 1]):
                    o = acol[t] * 3
                    j0, j1, j2 = JJ[k, i, o], JJ[k, i, o + 1], JJ[k, i, o + 2]
                    JJ[k, i, K + o] += w1 * j2 - w2 * j1
                    JJ[k, i, K + o + 1] += w2 * j0 - w0 * j2
                    JJ[k, i, K + o + 2] += w0 * j1 - w1 * j0

    # c = E est + e0 (cz, cp_0, cp_1, bz); z_hat; W = cp - mid cz; J*^_k = W_k JA_k^T
    K3 = 3 * K
    e0 = consts[ints[C_e0]:ints[C_e0] + K3 + 1]
    c = work[ints[W_c]:ints[W_c] + K3 + 1]
    mid = work[ints[W_mid]:ints[W_mid] + 2 * N]
    WW = work[ints[W_WW]:ints[W_WW] + N * 2 * 2 * K].reshape((N, 2, 2 * K))
    J = work[ints[W_J]:ints[W_J] + 2 * N * n].reshape((2 * N, n))
    G = work[ints[W_G]:ints[W_G] + 4 * N * N].reshape((2 * N, 2 * N))
    for r in range(K3 + 1):
        c[r] = e0[r]
    _sparse_apply(ints, consts, est_kin, c, K3 + 1, True)
    for k in range(N):
        acc = c[K3]
        for t in range(rptr[k], rptr[k + 1]):
            r = rcol[t]
            acc += A[k, r] * c[r]
        z_hat[k] = acc
        for rr in range(2):
            mk = 0.5 * (x[2 * k + rr] + x_d[2 * k + rr])
            mid[2 * k + rr] = mk
            base = K + rr * K
            row = 2 * k + rr
            for i in range(n):
                J[row, i] = 0.0
            for t in range(rptr[k], rptr[k + 1]):
                r = rcol[t]
                w = c[base + r] - mk * c[r]
                WW[k, rr, K + r] = w
                for i in range(n):
                    J[row, i] += w * JJ[k, i, r]
    rows = 2 * N
    for a in range(rows):
        for b in range(a, rows):
            acc = 0.0
            for i in range(n):
                acc += J[a, i] * J[b, i]
            G[a, b] = acc
            G[b, a] = acc
    # (J J^T)^-1 and sigma_min as visadapt.controllers.reference.gram_inverse (undamped)
    Ginv = work[ints[W_Ginv]:ints[W_Ginv] + rows * rows].reshape((rows, rows))
    if N == 1:
        ga, gb, gd = G[0, 0], G[0, 1], G[1, 1]
        lmax = 0.5 * (ga + gd) + np.hypot(0.5 * (ga - gd), gb)
        lmin = (ga * gd - gb * gb) / lmax if lmax > 0 else 0.0
        if lmin > rcond * lmax:
            det = lmin * lmax
            Ginv[0, 0] = gd / det
            Ginv[0, 1] = -gb / det
            Ginv[1, 0] = -gb / det
            Ginv[1, 1] = ga / det
            return np.sqrt(lmin)
    else:
        w, Vg = np.linalg.eigh(G)
        if w[0] > rcond * w[rows - 1]:
            for a in range(rows):
                for b in range(rows):
                    acc = 0.0
                    for j in range(rows):
                        acc += Vg[a, j] * Vg[b, j] / w[j]
                    Ginv[a, b] = acc
            return np.sqrt(w[0])
    # near rank loss: the SVD route (U diag(1/S^2) U^T, sigma_min = S[-1])
    U, S, _ = np.linalg.svd(J, False)
    ns = S.shape[0]
    for a in range(rows):
        for b in range(rows):
            acc = 0.0
            for j in range(ns):
                acc += U[a, j] * U[b, j] / (S[j] * S[j])
            Ginv[a, b] = acc
    return S[ns - 1]


@_jit
def _sym_apply(G, v, out, diagonal, negate):
    """out = (+/-) G v for a symmetric G (axpy over its rows)."""
    n = v.shape[0]
    sg = -1.0 if negate else 1.0
    if diagonal:
        for a in range(n):
            out[a] = sg * G[a, a] * v[a]
        return
    for a in range(n):
        out[a] = 0.0
    for b in range(n):
        vb = sg * v[b]
        if vb != 0.0:
            for a in range(n):
                out[a] += G[b, a] * vb


# -- middle: eq. 22, kinematic adaptation, eq. 23 -----------------------------------------------


@_jit
def middle(ints, consts, work, stage, scal, dq, x, x_d, dx, dx_d, ddx_d, z_hat, error, dq_r,
           kr, s, ddq_r):
    """stage 0: everything; 1: up to the raw kinematic rates and the regressors Y_z*, Y_perp
    (the caller normalises); 2: from the rates on. scal = [alpha, rate factor, y_ref_z,
    y_ref_perp, k1, k2, caller's scale_z, caller's scale_p].

    eq. 22: y = (J J^T)^-1 z_hat dx_r, dq_r = J^T y; eqs. 30-31 / 37-38: kr =
    blockdiag(-Gamma_z, Gamma_perp) E^T [u; w; c1] (Y_z*^T e, Y_perp^T e contracted first);
    then the scaling (ramp x normalised gradient), d/dt J*^, d/dt z_hat with the scaled rates,
    eq. 23, s = dq - dq_r, v1 = k1 (dq + dq_r), v2 = k2 (dq - dq_r)."""
    N, n, K = ints[H_N], ints[H_n], ints[H_K]
    m1, m2 = ints[H_m1], ints[H_m2]
    flags = ints[H_FLAGS]
    torque_law = (flags & 1) != 0
    adapt_ref = (flags & 2) != 0
    norm = ints[H_NORM]
    R2 = 2 * N
    K3 = 3 * K
    nk = m1 + m2
    alpha = scal[0]
    JJ = work[ints[W_JJ]:ints[W_JJ] + N * n * 2 * K].reshape((N, n, 2 * K))
    A = work[ints[W_A]:ints[W_A] + N * K].reshape((N, K))
    dA = work[ints[W_dA]:ints[W_dA] + N * K].reshape((N, K))
    c = work[ints[W_c]:ints[W_c] + K3 + 1]
    mid = work[ints[W_mid]:ints[W_mid] + R2]
    WW = work[ints[W_WW]:ints[W_WW] + N * 2 * 2 * K].reshape((N, 2, 2 * K))
    J = work[ints[W_J]:ints[W_J] + R2 * n].reshape((R2, n))
    Ginv = work[ints[W_Ginv]:ints[W_Ginv] + R2 * R2].reshape((R2, R2))
    dx_r = work[ints[W_dx_r]:ints[W_dx_r] + R2]
    y = work[ints[W_y]:ints[W_y] + R2]
    XJ = work[ints[W_XJ]:ints[W_XJ] + N * K].reshape((N, K))
    uw = work[ints[W_uw]:ints[W_uw] + K3 + 1]
    tk = work[ints[W_tk]:ints[W_tk] + nk]
    Ys = work[ints[W_Ys]:ints[W_Ys] + R2 * m1].reshape((R2, m1))
    Yp = work[ints[W_Yp]:ints[W_Yp] + R2 * m2].reshape((R2, m2))
    col = ints[ints[I_Ecol]:]
    row = ints[ints[I_Erow]:]
    val = consts[ints[C_Ev]:]
    rptr = ints[ints[I_rptr]:]
    rcol = ints[ints[I_rcol]:]
    if stage != 2:
        for r in range(R2):
            error[r] = x[r] - x_d[r]
            dx_r[r] = dx_d[r] - alpha * error[r]
        for a in range(R2):
            acc = 0.0
            for b in range(R2):
                acc += Ginv[a, b] * (z_hat[b // 2] * dx_r[b])
            y[a] = acc
        for i in range(n):
            dq_r[i] = 0.0
        for r in range(R2):
            yr = y[r]
            for i in range(n):
                dq_r[i] += J[r, i] * yr
        if torque_law and not adapt_ref:
            for k in range(N):
                for t in range(rptr[k], rptr[k + 1]):
                    r = rcol[t]
                    XJ[k, r] = dA[k, r]
        else:
            for k in range(N):
                for t in range(rptr[k], rptr[k + 1]):
                    XJ[k, rcol[t]] = 0.0
                for i in range(n):
                    xi = dq_r[i] if adapt_ref else dq[i]
                    for t in range(rptr[k], rptr[k + 1]):
                        r = rcol[t]
                        XJ[k, r] += xi * JJ[k, i, r]
        c1 = 0.0
        for r in range(K3 + 1):
            uw[r] = 0.0
        for k in range(N):
            e0, e1 = error[2 * k], error[2 * k + 1]
            a1 = e0 * dx_r[2 * k] + e1 * dx_r[2 * k + 1]
            a2 = e0 * mid[2 * k] + e1 * mid[2 * k + 1]
            c1 += a1
            for t in range(rptr[k], rptr[k + 1]):
                r = rcol[t]
                uw[r] += a1 * A[k, r] + a2 * XJ[k, r]
                uw[K + r] += e0 * XJ[k, r]
                uw[2 * K + r] += e1 * XJ[k, r]
        uw[K3] = c1
        for j in range(nk):  # tk = E^T uw
            acc = 0.0
            for idx in range(col[j], col[j + 1]):
                acc += val[idx] * uw[row[idx]]
            tk[j] = acc
        Gz = consts[ints[C_Gz]:ints[C_Gz] + m1 * m1].reshape((m1, m1))
        Gp = consts[ints[C_Gp]:ints[C_Gp] + m2 * m2].reshape((m2, m2))
        _sym_apply(Gz, tk[:m1], kr[:m1], (flags & 16) != 0, True)
        _sym_apply(Gp, tk[m1:], kr[m1:], (flags & 32) != 0, False)
        if norm != 0:  # the regressors themselves: Y_z* = dx_r (x) cz_coef + mid (x) XJ CzY
            for k in range(N):
                for sj in range(m1):
                    pa = 0.0
                    pb = 0.0
                    for idx in range(col[sj], col[sj + 1]):
                        r = row[idx]
                        if r < K:
                            pa += val[idx] * A[k, r]
                            pb += val[idx] * XJ[k, r]
                        elif r == K3:
                            pa += val[idx]
                    for rr in range(2):
                        Ys[2 * k + rr, sj] = dx_r[2 * k + rr] * pa + mid[2 * k + rr] * pb
                for sj in range(m2):
                    p0 = 0.0
                    p1 = 0.0
                    for idx in range(col[m1 + sj], col[m1 + sj + 1]):
                        r = row[idx]
                        if K <= r < 2 * K:
                            p0 += val[idx] * XJ[k, r - K]
                        elif 2 * K <= r < K3:
                            p1 += val[idx] * XJ[k, r - 2 * K]
                    Yp[2 * k, sj] = p0
                    Yp[2 * k + 1, sj] = p1
        if stage == 1:
            return
    # scale the kinematic rates: ramp x normalised gradient (Robustness.normalisation)
    f = scal[1]
    if norm == 1:
        fz = 1.0
        fp = 1.0
        if scal[2] != 0.0:
            ss = 0.0
            for a in range(R2):
                for b in range(m1):
                    ss += Ys[a, b] * Ys[a, b]
            fz = 1.0 / (1.0 + ss / scal[2] ** 2)
        if scal[3] != 0.0:
            ss = 0.0
            for a in range(R2):
                for b in range(m2):
                    ss += Yp[a, b] * Yp[a, b]
            fp = 1.0 / (1.0 + ss / scal[3] ** 2)
        sz, sp = f * fz, f * fp
    elif norm == 2:
        sz, sp = scal[6], scal[7]
    else:
        sz, sp = f, f
    if sz != 1.0 or sp != 1.0:
        for a in range(nk):
            kr[a] *= sz if a < m1 else sp
    for i in range(n):
        s[i] = dq[i] - dq_r[i]
    if not torque_law:
        return
    dc = work[ints[W_dc]:ints[W_dc] + K3 + 1]
    dJ = work[ints[W_dJ]:ints[W_dJ] + R2 * n].reshape((R2, n))
    inner = work[ints[W_inner]:ints[W_inner] + R2]
    dJty = work[ints[W_dJty]:ints[W_dJty] + n]
    v1 = work[ints[W_v1]:ints[W_v1] + n]
    v2 = work[ints[W_v2]:ints[W_v2] + n]
    _sparse_apply(ints, consts, kr, dc, K3 + 1, False)
    for k in range(N):
        for rr in range(2):
            dm = 0.5 * (dx[2 * k + rr] + dx_d[2 * k + rr])
            mk = mid[2 * k + rr]
            base = K + rr * K
            j = 2 * k + rr
            for i in range(n):
                dJ[j, i] = 0.0
            for t in range(rptr[k], rptr[k + 1]):
                r = rcol[t]
                dw = dc[base + r] - dm * c[r] - mk * dc[r]
                WW[k, rr, r] = dw
                w = WW[k, rr, K + r]
                for i in range(n):
                    dJ[j, i] += dw * JJ[k, i, r] + w * JJ[k, i, K + r]
    for i in range(n):
        dJty[i] = 0.0
    for r in range(R2):
        yr = y[r]
        for i in range(n):
            dJty[i] += dJ[r, i] * yr
    for k in range(N):
        dz = dc[K3]
        for t in range(rptr[k], rptr[k + 1]):
            r = rcol[t]
            dz += dA[k, r] * c[r] + A[k, r] * dc[r]
        for rr in range(2):
            j = 2 * k + rr
            ddx_r = ddx_d[j] - alpha * (dx[j] - dx_d[j])
            acc = z_hat[k] * ddx_r + dz * dx_r[j]
            for i in range(n):
                acc -= dJ[j, i] * dq_r[i] + J[j, i] * dJty[i]
            inner[j] = acc
    k1, k2 = scal[4], scal[5]
    for i in range(n):
        ddq_r[i] = dJty[i]
    for a in range(R2):
        g = 0.0
        for b in range(R2):
            g += Ginv[a, b] * inner[b]
        for i in range(n):
            ddq_r[i] += J[a, i] * g
    for i in range(n):
        v1[i] = k1 * (dq[i] + dq_r[i])
        v2[i] = k2 * (dq[i] - dq_r[i])


# -- torque and dynamic adaptation ------------------------------------------------------------


@_jit
def torque(ints, consts, work, Y1, Y2, Y3, a_d, s, kr, tau, rates_out):
    """Y_d from the regressor calls (2 Y1 - Y2, or split gravity [Y1 - Y2 | Y3]) in full /
    base / user coordinates; tau = feedback + Y_d a_d (+ known torque Y_full pi0);
    rates = [-Gamma_d Y_d^T s, kr]. Returns False when the regressor is not finite."""
    N, n, p, nf = ints[H_N], ints[H_n], ints[H_p], ints[H_nf]
    flags = ints[H_FLAGS]
    split = (flags & 4) != 0
    has_offset = (flags & 8) != 0
    coords = ints[H_COORDS]
    fb = ints[H_FB]
    full = work[ints[W_full]:ints[W_full] + n * nf].reshape((n, nf))
    Y = work[ints[W_Y]:ints[W_Y] + n * p].reshape((n, p))
    ys = work[ints[W_ys]:ints[W_ys] + p]
    h = nf // 2
    bad = False
    for i in range(n):
        for j in range(nf):
            if split:
                v = Y1[i, j] - Y2[i, j] if j < h else Y3[i, j - h]
            else:
                v = 2.0 * Y1[i, j] - Y2[i, j]
            full[i, j] = v
            bad |= v - v != 0.0  # NaN or inf
    if bad:
        return False
    if coords == 1:
        kept = ints[ints[I_kept]:ints[I_kept] + p]
        for i in range(n):
            for a in range(p):
                Y[i, a] = full[i, kept[a]]
    elif coords == 2:
        T = consts[ints[C_T]:ints[C_T] + nf * p].reshape((nf, p))
        for i in range(n):
            for a in range(p):
                Y[i, a] = 0.0
            for j in range(nf):
                fij = full[i, j]
                if fij != 0.0:
                    for a in range(p):
                        Y[i, a] += fij * T[j, a]
    else:
        for i in range(n):
            for a in range(p):
                Y[i, a] = full[i, a]
    Kmat = consts[ints[C_Kmat]:ints[C_Kmat] + n * n].reshape((n, n))
    pi0 = consts[ints[C_pi0]:ints[C_pi0] + nf]
    for i in range(n):
        tau[i] = 0.0
    for a in range(p):
        ad = a_d[a]
        for i in range(n):
            tau[i] += Y[i, a] * ad
    if has_offset:
        for j in range(nf):
            pj = pi0[j]
            if pj != 0.0:
                for i in range(n):
                    tau[i] += full[i, j] * pj
    if fb == 1:
        for j in range(n):
            sj = s[j]
            for i in range(n):
                tau[i] -= Kmat[i, j] * sj
    elif fb >= 2:
        R2 = 2 * N
        J = work[ints[W_J]:ints[W_J] + R2 * n].reshape((R2, n))
        K1 = consts[ints[C_K1]:ints[C_K1] + R2 * R2].reshape((R2, R2))
        for a in range(R2):
            js = 0.0
            for j in range(n):
                js += J[a, j] * s[j]
            for b in range(R2):
                g = K1[b, a] * js
                for i in range(n):
                    tau[i] -= J[b, i] * g
        if fb == 3:  # robust mode's null-space damping: tau -= D s,
            #           D = K - K J^T (J K J^T)^-1 J K  (TransposeJacobianController)
            KJt = np.empty((n, R2))
            Ks = np.empty(n)
            for i in range(n):
                acc = 0.0
                for j in range(n):
                    acc += Kmat[i, j] * s[j]
                Ks[i] = acc
                for a in range(R2):
                    acc = 0.0
                    for j in range(n):
                        acc += Kmat[i, j] * J[a, j]
                    KJt[i, a] = acc
            A = np.empty((R2, R2))
            c = np.empty(R2)
            for a in range(R2):
                acc = 0.0
                for j in range(n):
                    acc += J[a, j] * Ks[j]
                c[a] = acc
                for b in range(R2):
                    acc = 0.0
                    for j in range(n):
                        acc += J[a, j] * KJt[j, b]
                    A[a, b] = acc
            L = np.zeros((R2, R2))  # Cholesky of J K J^T (SPD)
            for a in range(R2):
                for b in range(a + 1):
                    acc = A[a, b]
                    for k in range(b):
                        acc -= L[a, k] * L[b, k]
                    if a == b:
                        L[a, a] = np.sqrt(acc)
                    else:
                        L[a, b] = acc / L[b, b]
            for a in range(R2):  # forward substitution
                acc = c[a]
                for k in range(a):
                    acc -= L[a, k] * c[k]
                c[a] = acc / L[a, a]
            for a in range(R2 - 1, -1, -1):  # back substitution
                acc = c[a]
                for k in range(a + 1, R2):
                    acc -= L[k, a] * c[k]
                c[a] = acc / L[a, a]
            for i in range(n):
                acc = Ks[i]
                for a in range(R2):
                    acc -= KJt[i, a] * c[a]
                tau[i] -= acc
    for b in range(p):
        ys[b] = 0.0
    for i in range(n):
        si = s[i]
        for b in range(p):
            ys[b] += Y[i, b] * si
    negGd = consts[ints[C_negGd]:ints[C_negGd] + p * p].reshape((p, p))
    _sym_apply(negGd, ys, rates_out[:p], (flags & 64) != 0, False)
    for a in range(kr.shape[0]):
        rates_out[p + a] = kr[a]
    return True
