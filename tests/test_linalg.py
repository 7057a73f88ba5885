"""Rank-revealing solves on exactly singular inputs: no result depends on rounding.

Each singular matrix below is singular in floating point too (integer entries, or a product of
integer matrices computed exactly), so an LU solve would raise or not depending on rounding
and on the CPU. ``right_pinv`` must give the Moore-Penrose pseudo-inverse (the old formula
``A^T (A A^T + lambda^2 I)^-1`` where that is regular), ``solve_small`` the minimum-norm
least-squares solution, both backends the same, and never ``LinAlgError``.
"""

from __future__ import annotations

import numpy as np
import pytest

from visadapt._numerics import jit as _jit
from visadapt._numerics.rank import RANK_RTOL, independent_columns, right_pinv

#: both backends, always: the test extras install numba (the 'fast' extra), so a missing
#: compiled backend fails here instead of passing by skipping
BACKENDS = ["numpy", "numba"]


def interaction_matrix(points, depth=1.0):
    """The classic 2N x 6 image Jacobian of normalised points (x, y) at one depth."""
    rows = []
    for x, y in points:
        rows.append([-1 / depth, 0.0, x / depth, x * y, -(1 + x * x), y])
        rows.append([0.0, -1 / depth, y / depth, 1 + y * y, -x * y, -x])
    return np.array(rows)


def four_coplanar_points_one_twist():
    """8 x 7, rank 6 exactly: four coplanar points at depth 1 moved by one 6-D twist of a
    7-joint arm (an integer 6 x 7 Jacobian): J = L T, integers, so exact in floating point."""
    L = interaction_matrix([(-1, -1), (1, -1), (1, 1), (-1, 1)])
    T = np.hstack([np.eye(6) + np.triu(np.ones((6, 6)), 1), np.arange(1.0, 7.0)[:, None]])
    return L @ T


SINGULAR = {
    "zero": np.zeros((3, 5)),
    "duplicated-rows": np.array([[1.0, 2, 0, -1, 3], [1.0, 2, 0, -1, 3], [0.0, 1, 4, 2, -2]]),
    "rank-1": np.outer([1.0, -2, 3], [2.0, 0, 1, -1, 4]),
    "tall-8x7-rank-6": four_coplanar_points_one_twist(),
}


def assert_moore_penrose(A, P, atol):
    """The four Penrose conditions: A P A = A, P A P = P, A P and P A symmetric."""
    np.testing.assert_allclose(A @ P @ A, A, atol=atol)
    np.testing.assert_allclose(P @ A @ P, P, atol=atol)
    np.testing.assert_allclose(A @ P, (A @ P).T, atol=atol)
    np.testing.assert_allclose(P @ A, (P @ A).T, atol=atol)


def test_the_tall_case_is_exactly_rank_6():
    J = four_coplanar_points_one_twist()
    assert J.shape == (8, 7)
    assert np.array_equal(J, np.round(J))  # integers: no rounding in its construction
    s = np.linalg.svd(J, compute_uv=False)
    assert s[5] > 1e-3 * s[0] and s[6] < 1e-14 * s[0]


@pytest.mark.parametrize("damping", [0.0, 0.3])
def test_right_pinv_is_the_old_formula_on_well_conditioned_wide_matrices(damping):
    rng = np.random.default_rng(5)
    for m, n in ((2, 3), (2, 7), (6, 7), (4, 12)):
        A = rng.standard_normal((m, n))
        old = np.linalg.solve(A @ A.T + damping**2 * np.eye(m), A).T
        np.testing.assert_allclose(right_pinv(A, damping), old, rtol=0, atol=1e-12 * np.abs(old).max())


@pytest.mark.parametrize("case", sorted(SINGULAR))
def test_right_pinv_is_the_pseudo_inverse_of_singular_matrices(case):
    A = SINGULAR[case]
    P = right_pinv(A)
    assert P.shape == A.shape[::-1]
    np.testing.assert_allclose(P, np.linalg.pinv(A), atol=1e-12 * max(1.0, np.abs(P).max()))
    assert_moore_penrose(A, P, atol=1e-10 * max(1.0, np.abs(A).max()))
    if case == "zero":
        assert not P.any()


@pytest.mark.parametrize("case", sorted(SINGULAR))
def test_damped_right_pinv_is_the_damped_formula_wherever_that_is_regular(case):
    """With damping > 0, A A^T + lambda^2 I is regular even for tall or singular A: both agree."""
    A, lam = SINGULAR[case], 0.5
    old = np.linalg.solve(A @ A.T + lam**2 * np.eye(A.shape[0]), A).T
    np.testing.assert_allclose(right_pinv(A, lam), old, atol=1e-12)


def test_right_pinv_threshold_and_non_finite_input():
    """A singular value just below RANK_RTOL times the largest is dropped, just above kept;
    NaN in A gives NaN, not an exception."""
    for ratio, kept in ((0.5 * RANK_RTOL, False), (2.0 * RANK_RTOL, True)):
        P = right_pinv(np.diag([1.0, ratio, 0.0]))
        assert bool(P[1, 1] != 0.0) is kept
    assert np.isnan(right_pinv(np.array([[1.0, np.nan, 0.0]]))).all()


def _square_singular_cases():
    J = four_coplanar_points_one_twist()
    K = np.diag(np.arange(1.0, 8.0))
    return {
        "2x2-zero": np.zeros((2, 2)),
        "2x2-rank-1": np.array([[1.0, 2.0], [2.0, 4.0]]),
        "2x2-duplicated-rows": np.array([[3.0, -1.0], [3.0, -1.0]]),
        "3x3-duplicated-rows": np.array([[1.0, 2, 3], [1.0, 2, 3], [0.0, 1, 5]]),
        "6x6-rank-1": np.outer(np.arange(1.0, 7.0), [1.0, -1, 2, 0, 3, 1]),
        "8x8-gram-rank-6": J @ K @ J.T,  # the Gram system of the torque law's damping
    }


@pytest.mark.parametrize("backend", BACKENDS)
def test_solve_small_is_the_minimum_norm_solution_on_singular_input(backend):
    la = _jit.backend("visadapt._numerics.linalg", backend)
    b_rng = np.random.default_rng(2)
    for name, A in _square_singular_cases().items():
        b = b_rng.standard_normal(A.shape[0])
        with np.errstate(all="raise"):  # no division by a zero pivot either
            x = la.solve_small(A, b)
        expected = np.linalg.pinv(A, rcond=RANK_RTOL) @ b
        np.testing.assert_allclose(x, expected, atol=1e-10 * max(1.0, np.abs(expected).max()),
                                   err_msg=name)


@pytest.mark.parametrize("backend", BACKENDS)
def test_solve_small_regular_and_non_finite_input(backend):
    la = _jit.backend("visadapt._numerics.linalg", backend)
    rng = np.random.default_rng(4)
    for r in (1, 2, 3, 6, 8):
        M = rng.standard_normal((r, r)) + r * np.eye(r)
        b = rng.standard_normal(r)
        np.testing.assert_allclose(la.solve_small(M, b), np.linalg.solve(M, b), rtol=1e-12)
    # a pivot just above the threshold is a regular solve (huge, exact), just below is dropped
    A = np.diag([1.0, 2.0, 4.0 * RANK_RTOL])
    np.testing.assert_allclose(la.solve_small(A, np.ones(3)), [1.0, 0.5, 0.25 / RANK_RTOL])
    np.testing.assert_array_equal(la.solve_small(np.diag([1.0, 2.0, 0.5 * RANK_RTOL]), np.ones(3)),
                                  [1.0, 0.5, 0.0])
    assert np.isnan(la.solve_small(np.array([[1.0, np.inf], [0.0, 1.0]]), np.ones(2))).all()
    assert np.isnan(la.solve_small(np.full((3, 3), np.nan), np.ones(3))).all()


def test_solve_small_backends_agree_on_singular_and_symmetric_input():
    """Symmetric matrices tie in |A_ij| = |A_ji|: both backends must pick the same pivots."""
    rng = np.random.default_rng(8)
    cases = list(_square_singular_cases().values())
    for r in (3, 4, 6):
        B = rng.standard_normal((r, r - 1))
        cases += [B @ B.T, B @ B.T + np.eye(r)]
    plain, fast = (_jit.backend("visadapt._numerics.linalg", n) for n in ("numpy", "numba"))
    for A in cases:
        b = rng.standard_normal(A.shape[0])
        x0, x1 = plain.solve_small(A, b), fast.solve_small(A, b)
        np.testing.assert_allclose(x1, x0, rtol=1e-11, atol=1e-11 * np.abs(x0).max())


@pytest.mark.parametrize("backend", BACKENDS)
def test_null_space_damping_at_exact_rank_loss_without_regularisation(backend):
    """The transpose law's damping D s (D = K - J^T (J K^-1 J^T)^+ J) with mu = 0 on a J*^ that
    lost rank exactly (duplicated rows): finite, D >= 0 and D K^-1 J^T = 0 still hold."""
    torque = _jit.backend("visadapt.laws.torque", backend)
    J = np.array([[1.0, 2, 0, -1, 3, 0, 1], [1.0, 2, 0, -1, 3, 0, 1],
                  [0.0, 1, 4, 2, -2, 1, 0], [2.0, 0, 1, 0, 1, -1, 2]])
    K = np.diag(np.arange(1.0, 8.0))
    D = np.column_stack([torque.null_space_damping(J, K, e, 0.0) for e in np.eye(7)])
    assert np.isfinite(D).all()
    np.testing.assert_allclose(D @ np.linalg.solve(K, J.T), 0.0, atol=1e-12)
    np.testing.assert_allclose(D, D.T, atol=1e-12)
    assert np.linalg.eigvalsh(0.5 * (D + D.T)).min() > -1e-12


def test_independent_columns_on_exactly_dependent_columns():
    """Zero, duplicated and combined columns are folded onto the kept ones, exactly singular
    sample matrices included (the fold solves on full-column-rank kept columns only)."""
    base = np.array([[1.0, 0, 2], [0.0, 1, 1], [1.0, 1, 0], [2.0, -1, 1]])
    S = np.column_stack([base[:, 0], np.zeros(4), base[:, 1], base[:, 0], base[:, 2],
                         base[:, 0] - 2 * base[:, 2]])
    kept, fold = independent_columns(S)
    assert kept.tolist() == [0, 2, 4]
    np.testing.assert_allclose(S[:, kept] @ fold, S, atol=1e-12)
    kept0, fold0 = independent_columns(np.zeros((3, 2)))
    assert kept0.size == 0 and fold0.shape == (0, 2)


@pytest.mark.parametrize("seed", range(6))
def test_independent_columns_fold_is_the_least_squares_fold(seed):
    """The triangular-solve fold equals the general least-squares (SVD) fold on seeded
    rank-deficient sample matrices whose columns span six decades, wide ones included."""
    rng = np.random.default_rng(seed)
    rows, rank, cols = [(40, 7, 25), (12, 9, 30), (60, 20, 20)][seed % 3]
    S = rng.standard_normal((rows, rank)) @ rng.standard_normal((rank, cols))
    S *= 10.0 ** rng.uniform(-3, 3, cols)
    S[:, rng.integers(cols)] = 0.0
    kept, fold = independent_columns(S)
    assert kept.size == np.linalg.matrix_rank(S)
    reference, *_ = np.linalg.lstsq(S[:, kept], S, rcond=None)
    np.testing.assert_allclose(fold, reference, rtol=1e-9, atol=1e-9 * np.abs(reference).max())
    np.testing.assert_allclose(S[:, kept] @ fold, S, atol=1e-9 * np.abs(S).max())


@pytest.mark.parametrize("points", [6, 8])
def test_typical_regressor_norms_of_tall_panda_jacobians(points):
    """The call that raised LinAlgError on some CPUs: the bench's 6- and 8-point Panda J*^
    (2N x 7, rank 6) through laws.tuning.typical_regressor_norms."""
    from visadapt.experiments.bench.run import PANDA_POINTS
    from visadapt.experiments.scenarios.start_pose import default_camera, home_configuration
    from visadapt.laws.tuning import typical_regressor_norms
    from visadapt.model.robot import load_robot
    from visadapt.regressors.image import ImageRegressor
    from visadapt.regressors.unknowns import camera_generic, kinematics_generic

    robot = load_robot("panda", features=PANDA_POINTS[:points])
    q0 = home_configuration(robot, 0)
    camera = default_camera(robot, q0)
    image = ImageRegressor(robot, camera_generic(), kinematics_generic(robot))
    a_z, a_perp = image.coordinates(camera)
    x0 = camera.project(robot.feature_positions(q0)).ravel()
    nz, npp, z_hat, dq = typical_regressor_norms(image, q0, x0, a_z, a_perp, np.full(2 * points, 50.0))
    assert np.isfinite([nz, npp]).all() and np.isfinite(z_hat).all() and np.isfinite(dq).all()
    assert 0.0 < np.linalg.norm(dq) < 10.0  # a joint speed [rad/s] of the right order
