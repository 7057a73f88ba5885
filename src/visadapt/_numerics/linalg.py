"""Small linear-algebra tools shared by the regressors and the controllers: the kernels
(:mod:`visadapt._numerics.jit`); the rank-revealing pseudo-inverse and column choice live in
:mod:`visadapt._numerics.rank`. Arithmetic only: nothing here is a law or changes a proof.
The laws write plain expressions (``x - x_d``, ``-mv(K, s)``) with the named products
:func:`mv`, :func:`vm`, :func:`mm`: plain ``@`` here, hand loops when compiled, because
Numba's ``@`` on these small arrays made the one-point Panda step about 15 % slower (the
loops are the measured hot path; ``python scripts/step_profile.py`` times the step)."""

from __future__ import annotations

import numpy as np

from .jit import compiled_as, kernel
from .rank import RANK_RTOL

# skew(a)^T = (a @ SKEW_T).reshape(3, 3), with skew(a) b = a x b
SKEW_T = np.zeros((3, 9))
for _c, (_i, _j) in enumerate(((2, 1), (0, 2), (1, 0))):
    SKEW_T[_c, _i * 3 + _j] = -1.0
    SKEW_T[_c, _j * 3 + _i] = 1.0


@kernel
def skew_transposed(v: np.ndarray) -> np.ndarray:
    """``S(v_i)^T`` (m, 3, 3) of vectors v (m, 3), where ``S(a) b = a x b``: so that
    ``b @ S(a)^T = a x b`` for row vectors b."""
    return mm(v, SKEW_T).reshape((v.shape[0], 3, 3))


# Products of small arrays. Plain numpy here; the compiled backend takes the loop versions
# (at these sizes, 2-200 entries, a BLAS call costs more than the arithmetic). Loops run the
# innermost index over independent outputs (axpy form), which LLVM vectorises.


@kernel
def dot(a: np.ndarray, b: np.ndarray) -> float:
    """``a @ b`` of two vectors."""
    return a @ b


@compiled_as(dot)
def _dot_loops(a, b):
    acc = 0.0
    for i in range(a.shape[0]):
        acc += a[i] * b[i]
    return acc


@kernel
def smm(dense: np.ndarray, indptr: np.ndarray, indices: np.ndarray, values: np.ndarray,
        B: np.ndarray) -> np.ndarray:
    """``dense @ B`` for a constant sparse matrix given both dense and in CSR form
    (``indptr``, ``indices``, ``values``, e.g. from :func:`csr`)."""
    return dense @ B


@compiled_as(smm)
def _smm_loops(dense, indptr, indices, values, B):
    c = B.shape[1]
    out = np.zeros((dense.shape[0], c))
    for i in range(dense.shape[0]):
        for t in range(indptr[i], indptr[i + 1]):
            value, p = values[t], indices[t]
            for j in range(c):
                out[i, j] += value * B[p, j]
    return out


def csr(dense: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(indptr, indices, values)`` of a dense matrix (compressed sparse rows)."""
    rows, cols = np.nonzero(dense)
    indptr = np.searchsorted(rows, np.arange(dense.shape[0] + 1)).astype(np.int64)
    return indptr, cols.astype(np.int64), np.ascontiguousarray(dense[rows, cols])


@kernel
def mv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A @ x`` for a matrix A (r, c) and a vector x (c,)."""
    return A @ x


@compiled_as(mv)
def _mv_loops(A, x):
    r, c = A.shape
    out = np.zeros(r)
    for i in range(r):
        acc = 0.0
        for j in range(c):
            acc += A[i, j] * x[j]
        out[i] = acc
    return out


@kernel
def vm(x: np.ndarray, A: np.ndarray) -> np.ndarray:
    """``x @ A`` (= A^T x) for a vector x (r,) and a matrix A (r, c)."""
    return x @ A


@compiled_as(vm)
def _vm_loops(x, A):
    r, c = A.shape
    out = np.zeros(c)
    for i in range(r):
        xi = x[i]
        for j in range(c):
            out[j] += xi * A[i, j]
    return out


@kernel
def mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A @ B`` for matrices A (r, k) and B (k, c)."""
    return A @ B


@compiled_as(mm)
def _mm_loops(A, B):
    r, k = A.shape
    c = B.shape[1]
    out = np.zeros((r, c))
    for i in range(r):
        for p in range(k):
            a = A[i, p]
            for j in range(c):
                out[i, j] += a * B[p, j]
    return out


@kernel
def solve_small(A: np.ndarray, b: np.ndarray, rtol: float = RANK_RTOL) -> np.ndarray:
    """``A^+ b`` for a small square matrix A (r, r): ``A^-1 b`` when A is regular, else the
    minimum-norm least-squares solution; the same rule on every CPU and in both backends.

    A is singular to ``rtol`` (dimensionless) when Gaussian elimination with complete pivoting meets a pivot
    of at most ``rtol`` times ``max|A_ij|`` (for r = 2: ``|det A| <= rtol max|A_ij|^2``, the
    closed form of the one-point Gram systems). Regular A: Cramer's rule (r = 2) or that
    elimination. Singular A: the SVD solution keeping singular values above ``rtol`` times the
    largest (zero for a zero matrix); never ``LinAlgError``. Non-finite A: all NaN (non-finite
    b propagates as in any solve)."""
    r = A.shape[0]
    if r == 0:
        return np.zeros(0)
    scale = np.abs(A).max()
    if not scale < np.inf:  # NaN or infinity in A
        return np.full(r, np.nan)
    if scale == 0.0:
        return np.zeros(r)
    if r == 2:
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        if abs(det) > rtol * scale * scale:
            out = np.empty(2)
            out[0] = (A[1, 1] * b[0] - A[0, 1] * b[1]) / det
            out[1] = (A[0, 0] * b[1] - A[1, 0] * b[0]) / det
            return out
        return min_norm_solve(A, b, rtol)
    x = pivoted_solve(A, b, rtol * scale)
    return x if x.shape[0] == r else min_norm_solve(A, b, rtol)


@kernel
def pivoted_solve(A: np.ndarray, b: np.ndarray, tol: float) -> np.ndarray:
    """``A^-1 b`` by Gaussian elimination with complete pivoting (A (r, r), r >= 1; LAPACK's
    ``dgetc2`` / ``dgesc2``), or an empty vector when a pivot is at most ``tol`` [units of
    A]: A singular to that tolerance. The compiled form is the same algorithm as loops
    (the same pivot choices: the last maximum in row-major order)."""
    from scipy.linalg.lapack import dgesc2, dgetc2

    lu, ipiv, jpiv, _ = dgetc2(A)
    if not np.abs(np.diag(lu)).min() > tol:
        return np.zeros(0)
    x, scale = dgesc2(lu, b, ipiv, jpiv)
    return x / scale


@compiled_as(pivoted_solve)
def _pivoted_solve_loops(A, b, tol):
    r = A.shape[0]
    M, y = A.astype(np.float64), b.astype(np.float64)
    cols = np.arange(r)
    for k in range(r):
        best, pi, pj = -1.0, k, k
        for i in range(k, r):
            for j in range(k, r):
                if abs(M[i, j]) >= best:
                    best, pi, pj = abs(M[i, j]), i, j
        if not best > tol:
            return np.zeros(0)
        for j in range(r):
            M[k, j], M[pi, j] = M[pi, j], M[k, j]
        y[k], y[pi] = y[pi], y[k]
        for i in range(r):
            M[i, k], M[i, pj] = M[i, pj], M[i, k]
        cols[k], cols[pj] = cols[pj], cols[k]
        for i in range(k + 1, r):
            lk = M[i, k] / M[k, k]
            for j in range(k, r):
                M[i, j] -= lk * M[k, j]
            y[i] -= lk * y[k]
    x = np.empty(r)
    for k in range(r - 1, -1, -1):
        acc = y[k]
        for j in range(k + 1, r):
            acc -= M[k, j] * x[cols[j]]
        x[cols[k]] = acc / M[k, k]
    return x


@kernel
def min_norm_solve(A: np.ndarray, b: np.ndarray, rtol: float) -> np.ndarray:
    """Minimum-norm least-squares ``A^+ b`` by SVD (A (m, n) finite), singular values at most
    ``rtol`` (dimensionless) times the largest taken as zero."""
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    c = vm(b, U)
    cut = rtol * S[0] if S.shape[0] else 0.0
    for i in range(S.shape[0]):
        c[i] = c[i] / S[i] if S[i] > cut else 0.0
    return vm(c, Vt)


@kernel
def suffix_sums(W: np.ndarray) -> np.ndarray:
    """Rows ``i = 0 .. m-1``: ``sum_{j > i} W[j]``; row m: ``sum_j W[j]`` ((m + 1, c) of (m, c))."""
    out = np.zeros((W.shape[0] + 1, W.shape[1]))
    out[:-2] = np.cumsum(W[:0:-1], axis=0)[::-1]
    out[-1] = out[0] + W[0]
    return out


@compiled_as(suffix_sums)
def _suffix_sums_loops(W):
    m, c = W.shape
    out = np.zeros((m + 1, c))
    for i in range(m - 2, -1, -1):
        for j in range(c):
            out[i, j] = out[i + 1, j] + W[i + 1, j]
    for j in range(c):
        out[m, j] = out[0, j] + W[0, j]
    return out


@kernel
def prefix_sums(W: np.ndarray) -> np.ndarray:
    """Rows ``i``: ``sum_{j <= i} W[j]`` (cumulative sum along the first axis)."""
    return np.cumsum(W, axis=0)


@compiled_as(prefix_sums)
def _prefix_sums_loops(W):
    m, c = W.shape
    out = np.empty((m, c))
    for j in range(c):
        out[0, j] = W[0, j]
    for i in range(1, m):
        for j in range(c):
            out[i, j] = out[i - 1, j] + W[i, j]
    return out


@kernel
def bmatmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched matrix product ``a[i] @ b[i]`` of (B, r, k) and (B, k, c) arrays."""
    return np.matmul(a, b)


@compiled_as(bmatmul)
def _bmatmul_loops(a, b):  # Numba has no batched matmul
    n, r, k = a.shape
    c = b.shape[2]
    out = np.zeros((n, r, c))
    for i in range(n):
        for m in range(r):
            for p in range(k):
                x = a[i, m, p]
                for j in range(c):
                    out[i, m, j] += x * b[i, p, j]
    return out


# Packed constants: a compiled call costs about 65 ns per array argument (typing and
# unboxing), so the laws' constant arrays travel as one float buffer and a layout table.


def pack(*arrays) -> tuple[np.ndarray, np.ndarray]:
    """``(buffer, layout)``: the arrays (1-3 dimensions, any size, zero included) copied into
    one float64 buffer, and an int64 table ``(len(arrays), 4)`` of offset and shape for
    :func:`unpack1` / :func:`unpack2` / :func:`unpack3` (entry i is ``arrays[i]``)."""
    layout = np.zeros((len(arrays), 4), dtype=np.int64)
    parts, offset = [], 0
    for i, a in enumerate(arrays):
        a = np.asarray(a, dtype=float)
        if not 1 <= a.ndim <= 3:
            raise ValueError(f"pack takes 1-3 dimensional arrays, got shape {a.shape}")
        layout[i, 0] = offset
        layout[i, 1:1 + a.ndim] = a.shape
        parts.append(a.ravel())
        offset += a.size
    return (np.concatenate(parts) if parts else np.zeros(0)), layout


@kernel
def unpack1(buffer: np.ndarray, layout: np.ndarray, i: int) -> np.ndarray:
    """Entry i of :func:`pack` as a vector (a view)."""
    o = layout[i, 0]
    return buffer[o:o + layout[i, 1]]


@kernel
def unpack2(buffer: np.ndarray, layout: np.ndarray, i: int) -> np.ndarray:
    """Entry i of :func:`pack` as a matrix (a view)."""
    o, r, c = layout[i, 0], layout[i, 1], layout[i, 2]
    return buffer[o:o + r * c].reshape((r, c))


@kernel
def unpack3(buffer: np.ndarray, layout: np.ndarray, i: int) -> np.ndarray:
    """Entry i of :func:`pack` as a 3-D array (a view)."""
    o, a, b, c = layout[i, 0], layout[i, 1], layout[i, 2], layout[i, 3]
    return buffer[o:o + a * b * c].reshape((a, b, c))
