"""Small linear-algebra tools shared by the regressors and the controllers."""

from __future__ import annotations

import numpy as np

from ._jit import compiled_as, kernel

# skew(a)^T = (a @ SKEW_T).reshape(3, 3), with skew(a) b = a x b
SKEW_T = np.zeros((3, 9))
for _c, (_i, _j) in enumerate(((2, 1), (0, 2), (1, 0))):
    SKEW_T[_c, _i * 3 + _j] = -1.0
    SKEW_T[_c, _j * 3 + _i] = 1.0


@kernel
def skew_transposed(v: np.ndarray) -> np.ndarray:
    """``S(v_i)^T`` (m, 3, 3) of vectors v (m, 3), where ``S(a) b = a x b``: so that
    ``b @ S(a)^T = a x b`` for row vectors b."""
    return (v @ SKEW_T).reshape((v.shape[0], 3, 3))


@kernel
def bmatmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched matrix product ``a[i] @ b[i]`` of (B, r, k) and (B, k, c) arrays."""
    return np.matmul(a, b)


@compiled_as(bmatmul)
def _bmatmul_loops(a, b):  # Numba has no batched matmul
    out = np.empty((a.shape[0], a.shape[1], b.shape[2]))
    for i in range(a.shape[0]):
        out[i] = np.ascontiguousarray(a[i]) @ np.ascontiguousarray(b[i])
    return out


def independent_columns(S: np.ndarray, rtol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Greedy, order-preserving choice of independent columns of a sample matrix.

    Columns are visited in order; a column is kept when its component orthogonal to the
    columns kept so far exceeds ``rtol`` times the largest column norm. The order of the
    columns is therefore a preference order: put the names that should survive first.

    Returns:
        kept: indices of the kept columns (in order).
        fold: ``(len(kept), S.shape[1])`` matrix with ``S == S[:, kept] @ fold`` (to rounding),
            so that for any parameter vector ``a`` over all columns, ``S @ a ==
            S[:, kept] @ (fold @ a)``: ``fold @ a`` is the base-parameter vector.
    """
    S = np.asarray(S, dtype=float)
    n_cols = S.shape[1]
    scale = max(float(np.linalg.norm(S, axis=0).max(initial=0.0)), 1e-300)
    basis = np.zeros((S.shape[0], 0))
    kept: list[int] = []
    for j in range(n_cols):
        col = S[:, j]
        resid = col - basis @ (basis.T @ col)
        resid = resid - basis @ (basis.T @ resid)  # re-orthogonalise
        nrm = np.linalg.norm(resid)
        if nrm > rtol * scale:
            basis = np.hstack([basis, (resid / nrm)[:, None]])
            kept.append(j)
    kept_arr = np.asarray(kept, dtype=int)
    fold = np.zeros((len(kept), n_cols))
    if kept:
        sol, *_ = np.linalg.lstsq(S[:, kept_arr], S, rcond=None)
        fold[:] = sol
        fold[:, kept_arr] = np.eye(len(kept))
    return kept_arr, fold


def right_pinv(A: np.ndarray, damping: float = 0.0) -> np.ndarray:
    """Right pseudo-inverse A^T (A A^T + damping^2 I)^-1 of a wide matrix (m <= n).

    With ``damping = 0`` this is the standard generalised inverse used in eq. 22.
    """
    AAt = A @ A.T
    if damping:
        AAt = AAt + damping**2 * np.eye(A.shape[0])
    return np.linalg.solve(AAt, A).T
