"""Small dense solvers of the estimate projection (:mod:`visadapt.adaptation.consistency`),
written by hand as kernels: 4x4 symmetric eigen-decomposition and positive-definiteness test,
and the few-row non-negative quadratic program of the projection's dual (no LAPACK call, so
the per-step check costs a microsecond)."""

from __future__ import annotations

import numpy as np

from .._numerics.jit import kernel

__all__ = ["nonnegative_qp", "positive_definite", "solve_spd", "symmetric_eigen4"]


@kernel
def positive_definite(J: np.ndarray, shift: float) -> bool:
    """Whether the symmetric 4x4 ``J + shift I`` is positive definite, i.e. lambda_min(J) >
    -shift (Cholesky by hand: no LAPACK call on the step's common path)."""
    L = np.zeros((4, 4))
    for i in range(4):
        for j in range(i + 1):
            acc = J[i, j] + (shift if i == j else 0.0)
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                if acc <= 0.0:
                    return False
                L[i, i] = np.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    return True


@kernel
def symmetric_eigen4(A: np.ndarray, lam: np.ndarray, V: np.ndarray) -> None:
    """Eigenvalues ``lam`` (ascending) and unit eigenvectors (columns of ``V``) of the
    symmetric 4x4 ``A``, by cyclic Jacobi rotations (``A`` is not modified)."""
    B = A.copy()
    V[:, :] = 0.0
    for i in range(4):
        V[i, i] = 1.0
    scale = max(np.abs(B).max(), 1e-300)
    for _sweep in range(50):
        off = 0.0
        for p in range(3):
            for q in range(p + 1, 4):
                off += B[p, q] * B[p, q]
        if np.sqrt(off) <= 1e-13 * scale:  # (eigenvalues then exact to ~1e-26 scale^2 / gap)
            break
        for p in range(3):
            for q in range(p + 1, 4):
                if B[p, q] == 0.0:
                    continue
                theta = (B[q, q] - B[p, p]) / (2.0 * B[p, q])
                t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
                c = 1.0 / np.sqrt(t * t + 1.0)
                sn = t * c
                for k in range(4):  # B <- R^T B R, V <- V R (rotation in the (p, q) plane)
                    bkp, bkq = B[k, p], B[k, q]
                    B[k, p], B[k, q] = c * bkp - sn * bkq, sn * bkp + c * bkq
                for k in range(4):
                    bpk, bqk = B[p, k], B[q, k]
                    B[p, k], B[q, k] = c * bpk - sn * bqk, sn * bpk + c * bqk
                for k in range(4):
                    vkp, vkq = V[k, p], V[k, q]
                    V[k, p], V[k, q] = c * vkp - sn * vkq, sn * vkp + c * vkq
    order = np.argsort(np.array([B[0, 0], B[1, 1], B[2, 2], B[3, 3]]))
    W = V.copy()
    for n in range(4):
        lam[n] = B[order[n], order[n]]
        V[:, n] = W[:, order[n]]


@kernel
def solve_spd(H: np.ndarray, r: np.ndarray, idx: np.ndarray, shift: float) -> np.ndarray:
    """``z`` with ``(H[idx][:, idx] + shift I) z = r[idx]`` (symmetric positive semi-definite
    H, shift > 0), by Cholesky by hand (the systems here have a few rows)."""
    n = idx.size
    L = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            acc = H[idx[i], idx[j]] + (shift if i == j else 0.0)
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = np.sqrt(max(acc, shift))
            else:
                L[i, j] = acc / L[j, j]
    z = np.empty(n)
    for i in range(n):  # L w = r
        acc = r[idx[i]]
        for k in range(i):
            acc -= L[i, k] * z[k]
        z[i] = acc / L[i, i]
    for i in range(n - 1, -1, -1):  # L^T z = w
        acc = z[i]
        for k in range(i + 1, n):
            acc -= L[k, i] * z[k]
        z[i] = acc / L[i, i]
    return z


@kernel
def nonnegative_qp(H: np.ndarray, r: np.ndarray, k: int, lam: np.ndarray, wtol: float) -> None:
    """``lam[:k] >= 0`` minimising ``1/2 lam^T H lam - r^T lam`` (H = H[:k, :k] positive
    semi-definite), by the active-set method of Lawson & Hanson, in place.

    ``wtol`` [units of r]: a multiplier at 0 is optimal once its residual ``r_i - (H lam)_i``
    is at most ``wtol``. In the projection's dual the residual of row i is how far the point
    ``y + Gamma G^T lam`` still violates half-space i, so ``wtol`` belongs to the constraints'
    tolerance, not to H's scale: H carries the gain's metric, which may span many decades."""
    lam[:k] = 0.0
    free = np.zeros(k, dtype=np.bool_)
    Hk = H[:k, :k].copy()
    scale = max(1.0, np.abs(Hk).max())
    for _ in range(3 * k + 10):
        w = r[:k] - Hk @ lam[:k]
        j, wmax = -1, wtol
        for i in range(k):
            if not free[i] and w[i] > wmax:
                j, wmax = i, w[i]
        if j < 0:
            return
        free[j] = True
        for _inner in range(k + 1):
            idx = np.nonzero(free)[0]
            z = solve_spd(Hk, r, idx, 1e-14 * scale)
            if np.all(z > 0.0):
                lam[:k] = 0.0
                lam[idx] = z
                break
            t, leaving = 1.0, -1  # step from lam towards z until a free multiplier reaches 0
            for n in range(idx.size):
                if z[n] <= 0.0 and lam[idx[n]] / (lam[idx[n]] - z[n]) <= t:
                    t, leaving = lam[idx[n]] / (lam[idx[n]] - z[n]), n
            for n in range(idx.size):
                lam[idx[n]] += t * (z[n] - lam[idx[n]])
                if n == leaving or lam[idx[n]] <= 0.0:  # the one that reached 0 leaves exactly
                    lam[idx[n]] = 0.0  # (its rounding residue, kept free, stalled the method)
                    free[idx[n]] = False
