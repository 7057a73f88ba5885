"""Several feature points: which reference the law can use.

**The rank rule.** Every feature point rides the end-effector frame, so the points move with
one rigid twist: J*^ (2N x n) has rank at most ``r = min(n, r_twist)``, with ``r_twist`` the
rank of the map from the tool's twist (6,) to the points' velocities (3N,) (3 for one point,
5 for two or for collinear points, 6 otherwise; :func:`twist_rank`). The rule is decided from
that structure, never from rounding of a computed J*^:

* :func:`needs_least_squares`: ``2N > r``. eq. 22's ``(J*^ J*^T)^-1`` does not exist
  (Theorem 1 assumes full row rank); robust mode then uses the least-squares reference
  (:attr:`visadapt.laws.Robustness.least_squares`). Four corners of a marker
  (2N = 8) on a 6- or 7-joint arm.
* :func:`paper_law_singular`: ``r < min(2N, n)``. The published law's inverse (its SVD
  route, the pseudo-inverse when J*^ is tall of full column rank) divides by a zero
  singular value: paper mode cannot run it and says so (:class:`SingularGramMatrix`). Four
  points on the Panda (8 x 7, rank 6); not on the UR5 (8 x 6, rank 6).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError


class SingularGramMatrix(InputError):
    """Paper mode with a feature set whose J*^ cannot have the rank eq. 22 divides by."""

    def __init__(self, n_points: int, n: int, rank: int):
        self.n_points, self.n, self.rank = n_points, n, rank
        super().__init__(
            f"paper mode cannot run {n_points} feature points on this {n}-joint arm: J*^ is "
            f"{2 * n_points} x {n} of rank at most {rank} (the points move with one rigid "
            "twist), so the Gram matrix of eq. 22 is singular; use --mode robust (the "
            "least-squares reference) or fewer points")


def twist_rank(features) -> int:
    """Rank of the map from a rigid twist (v, w) to the velocities ``v + w x p_k`` of the
    points p_k (N, 3) [m] (offsets in the end-effector frame); singular values below 1e-9 x
    the largest count as zero."""
    p = np.asarray(features, dtype=float).reshape(-1, 3)
    rows = []
    for x, y, z in p:
        skew = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
        rows.append(np.hstack([np.eye(3), -skew]))
    s = np.linalg.svd(np.vstack(rows), compute_uv=False)
    return int(np.count_nonzero(s > 1e-9 * s[0]))


def rank_bound(robot) -> int:
    """The largest rank J*^ of ``robot``'s feature points can have: ``min(n, r_twist)``."""
    return min(int(robot.nv), twist_rank(robot.features))


def needs_least_squares(robot) -> bool:
    """``2N > rank_bound``: eq. 22 cannot give ``J*^ dq_r = z_hat dx_r`` (module docstring)."""
    return 2 * int(robot.n_features) > rank_bound(robot)


def paper_law_singular(robot) -> bool:
    """``rank_bound < min(2N, n)``: the published law divides by a zero singular value."""
    return rank_bound(robot) < min(2 * int(robot.n_features), int(robot.nv))


def check_paper_law(robot, mode: str) -> None:
    """Raise :class:`SingularGramMatrix` for paper mode on a feature set it cannot run."""
    if mode == "paper" and paper_law_singular(robot):
        raise SingularGramMatrix(int(robot.n_features), int(robot.nv), rank_bound(robot))
