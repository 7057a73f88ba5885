"""Rank-revealing tools outside the compiled kernels: the damped pseudo-inverse by SVD and
the greedy choice of independent columns. No result here depends on whether rounding makes an
exactly singular matrix exactly singular: ranks are decided by a relative threshold."""

from __future__ import annotations

import numpy as np

#: Relative threshold of the rank-revealing solves (dimensionless): a singular value
#: (:func:`right_pinv`) or an elimination pivot (:func:`visadapt._numerics.linalg.solve_small`) at
#: most ``RANK_RTOL`` times the largest counts as zero. Rounding leaves about 1e-17..1e-14 of
#: the largest on an exactly singular matrix (the rank-6 J*^ of 4+ points on one link:
#: ~1e-17), so the decision does not depend on the CPU; genuine ranks lie far above.
RANK_RTOL = 1e-12


def independent_columns(S: np.ndarray, rtol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Greedy, order-preserving choice of independent columns of a sample matrix.

    Columns are visited in order; a column is kept when its component orthogonal to the
    columns kept so far exceeds ``rtol`` (dimensionless) times the largest column norm. The order of the
    columns is therefore a preference order: put the names that should survive first.

    Returns:
        kept: indices of the kept columns (in order).
        fold: ``(len(kept), S.shape[1])`` matrix with ``S == S[:, kept] @ fold`` (to rounding),
            so that for any parameter vector ``a`` over all columns, ``S @ a ==
            S[:, kept] @ (fold @ a)``: ``fold @ a`` is the base-parameter vector.
    """
    S = np.asarray(S, dtype=float)
    n_rows, n_cols = S.shape
    scale = max(float(np.linalg.norm(S, axis=0).max(initial=0.0)), 1e-300)
    Qt = np.zeros((min(n_rows, n_cols), n_rows))  # orthonormal basis of the kept columns, by row
    kept: list[int] = []
    for j in range(n_cols):
        if len(kept) == Qt.shape[0]:
            break  # the kept columns span the whole column space
        basis = Qt[: len(kept)]
        resid = S[:, j] - basis.T @ (basis @ S[:, j])
        resid = resid - basis.T @ (basis @ resid)  # re-orthogonalise
        nrm = np.linalg.norm(resid)
        if nrm > rtol * scale:
            Qt[len(kept)] = resid / nrm
            kept.append(j)
    kept_arr = np.asarray(kept, dtype=int)
    fold = np.zeros((len(kept), n_cols))
    if kept:
        # S[:, kept] = Q R with R = Q^T S[:, kept] upper triangular (Gram-Schmidt), so the
        # least-squares fold S ~ S[:, kept] @ fold is R^-1 Q^T S: one triangular solve, where a
        # general least-squares solve (SVD) cost ~80 % of an 8-point image regressor's build
        Qt = Qt[: len(kept)]
        R = np.triu(Qt @ S[:, kept_arr])
        from scipy.linalg import solve_triangular  # (scipy: loaded when a regressor is built)

        fold[:] = solve_triangular(R, Qt @ S, lower=False)
        fold[:, kept_arr] = np.eye(len(kept))
    return kept_arr, fold


def right_pinv(A: np.ndarray, damping: float = 0.0, rtol: float = RANK_RTOL) -> np.ndarray:
    """Damped pseudo-inverse ``V diag(s_i / (s_i^2 + damping^2)) U^T`` of A (m, n) by SVD
    (``A = U diag(s) V^T``), singular values at most ``rtol`` (dimensionless) times the
    largest taken as zero: rank-revealing, the same on every CPU, never ``LinAlgError``.

    On a wide matrix of full row rank (m <= n) this is the right pseudo-inverse
    ``A^T (A A^T + damping^2 I)^-1`` of eq. 22 (``damping = 0``: the generalised inverse); on a
    tall or rank-deficient one, the minimum-norm least-squares (Moore-Penrose) pseudo-inverse.
    ``damping`` is in the units of A's singular values (for J*^: [px m/rad]). A zero matrix
    gives zeros (n, m); a non-finite one, NaN."""
    A = np.asarray(A, dtype=float)
    if not np.all(np.isfinite(A)):
        return np.full(A.shape[::-1], np.nan)
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    w = np.zeros_like(S)
    keep = S > rtol * S.max(initial=0.0)
    w[keep] = S[keep] / (S[keep] ** 2 + damping**2)
    return (Vt.T * w) @ U.T
