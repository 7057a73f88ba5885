"""Small linear-algebra tools shared by the regressors and the controllers."""

from __future__ import annotations

import numpy as np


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
    ``damping`` is in the units of A's singular values (for J*^: [px m/rad]).
    """
    AAt = A @ A.T
    if damping:
        AAt = AAt + damping**2 * np.eye(A.shape[0])
    return np.linalg.solve(AAt, A).T
