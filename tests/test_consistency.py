"""Projection of full-coordinate dynamic estimates onto the physically consistent set."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from visadapt import load_robot
from visadapt.adaptation.consistency import (
    MAX_CUTS,
    TOL,
    ConsistentSet,
    project_consistent,
    pseudo_inertia,
)
from visadapt.errors import InvalidParameterization
from visadapt.regressors.dynamic import DynamicRegressor


@functools.cache
def panda_set(backend="numpy"):
    robot = load_robot("panda", features=[[0.0, 0.0, 0.1]])
    dyn = DynamicRegressor(robot.model, coordinates="full")
    return dyn, ConsistentSet(dyn, backend=backend)


def _gain(p, seed):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((p, p))
    return np.diag(10.0 ** rng.uniform(-2, 3, p)) + 0.1 * A @ A.T  # SPD, badly scaled


def test_the_small_eigen_solver_and_cholesky_agree_with_lapack():
    from visadapt.adaptation.small_solvers import positive_definite, symmetric_eigen4

    rng = np.random.default_rng(1)
    lam, V = np.empty(4), np.empty((4, 4))
    for _ in range(20):
        A = rng.standard_normal((4, 4))
        A = A + A.T
        symmetric_eigen4(A, lam, V)
        assert np.allclose(lam, np.linalg.eigvalsh(A), atol=1e-12)
        assert np.allclose(A @ V, V * lam, atol=1e-11) and np.allclose(V.T @ V, np.eye(4), atol=1e-12)
        low = np.linalg.eigvalsh(A)[0]
        assert positive_definite(A, -low + 1e-9) and not positive_definite(A, -low - 1e-9)


def test_pseudo_inertia_is_the_second_moment_of_point_masses():
    rng = np.random.default_rng(0)
    r, m = rng.standard_normal((5, 3)), rng.uniform(0.1, 1.0, 5)
    I = sum(mi * (ri @ ri * np.eye(3) - np.outer(ri, ri)) for mi, ri in zip(m, r, strict=True))
    h = (m[:, None] * r).sum(0)
    pi = np.r_[m.sum(), h, I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2]]
    J = np.empty((4, 4))
    pseudo_inertia(pi, J)
    expect = sum(mi * np.outer(np.r_[ri, 1.0], np.r_[ri, 1.0]) for mi, ri in zip(m, r, strict=True))
    assert np.allclose(J, expect, atol=1e-12)


def test_the_urdf_is_inside_and_inconsistent_estimates_are_outside():
    dyn, cs = panda_set()
    truth = dyn.true_parameters()
    assert cs.contains(truth) and cs.contains(0.5 * truth) and cs.contains(np.zeros(dyn.p))
    bad = truth.copy()
    bad[10 + 9] = -0.5  # panda_link2.Izz < 0
    heavy = truth.copy()
    heavy[20] = 2 * cs.m_max[2]
    assert not cs.contains(bad) and not cs.contains(heavy)
    assert not cs.contains(-truth)


@pytest.mark.slow
def test_projection_lands_inside_and_never_moves_away_from_the_set():
    pytest.importorskip("numba")  # (far outside: hundreds of cuts, slow in plain Python)
    dyn, cs = panda_set("numba")
    truth = dyn.true_parameters()
    rng = np.random.default_rng(3)
    for trial in range(3):
        full = _gain(dyn.p, trial)
        for gamma in (np.diag(np.diag(full)), full):  # the laws' diagonal gain, and any SPD one
            W = np.linalg.inv(gamma)
            y = truth + rng.standard_normal(dyn.p) * np.abs(truth).max() * 0.5  # far outside
            assert not cs.contains(y)
            x = cs.project(y, gamma)
            if gamma is not full:  # (a full gain couples the bodies: slower, capped cutting)
                assert cs.contains(x, tol=1e-8)
            assert cs.violation(x).max() < 0.1 * cs.violation(y).max()
            # projection theorem: |x - a|_W^2 <= |y - a|_W^2 - |x - y|_W^2 for a in the set
            step = x - y
            for a in (truth, 0.5 * truth, np.zeros(dyn.p)):  # any member, not only the URDF
                assert (x - a) @ W @ (x - a) <= (y - a) @ W @ (y - a) - 0.999 * step @ W @ step


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_one_step_outside_is_projected_back_with_one_cut_per_body(backend):
    if backend == "numba":
        pytest.importorskip("numba")
    dyn, cs = panda_set(backend)
    truth = dyn.true_parameters()
    rng = np.random.default_rng(4)
    gamma = _gain(dyn.p, 7)
    W = np.linalg.inv(gamma)
    d = rng.standard_normal(dyn.p) * np.abs(truth).max()
    lo, hi = 0.0, 1.0  # the boundary along d, by bisection
    for _ in range(60):
        lo, hi = ((lo + hi) / 2, hi) if cs.contains(truth + (lo + hi) / 2 * d) else (lo, (lo + hi) / 2)
    y = truth + 1.01 * hi * d
    x = cs.project(y, gamma)
    assert cs.contains(x) and not cs.contains(y)
    assert np.linalg.norm(x - y) < 0.05 * np.linalg.norm(hi * d)
    assert (x - truth) @ W @ (x - truth) < (y - truth) @ W @ (y - truth)
    x = np.array(y)
    assert 1 <= project_consistent(x, gamma, cs.m_max, cs.L2, MAX_CUTS, TOL) <= 2


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_the_dual_qp_meets_its_optimality_conditions_on_nearly_dependent_cuts(backend):
    """Lawson & Hanson on 2-5 nearly parallel cuts in a metric of five decades, as a cutting
    plane iteration near a degenerate body makes them: lam >= 0, every residual at most
    ``wtol``, and zero residual where lam > 0. (A leaving multiplier's rounding residue,
    kept free, used to leave it a few 1e-9 off the solution.)"""
    if backend == "numba":
        pytest.importorskip("numba")
    from visadapt._numerics.jit import backend as kernels

    qp = kernels("visadapt.adaptation.small_solvers", backend).nonnegative_qp
    rng = np.random.default_rng(0)
    for _ in range(500):
        k = int(rng.integers(2, 6))
        g = rng.standard_normal(10) + 1e-2 * rng.standard_normal((k, 10)) * 10.0 ** rng.uniform(-4, 0, (k, 1))
        H = np.zeros((6, 6))
        H[:k, :k] = g @ np.diag(10.0 ** rng.uniform(-1, 4, 10)) @ g.T
        r = np.zeros(6)
        r[:k] = g @ rng.standard_normal(10) * 1e-6 + 1e-7 * rng.standard_normal(k)
        lam = np.zeros(6)
        qp(H, r, k, lam, 1e-16)
        w = r[:k] - H[:k, :k] @ lam[:k]
        slack = 1e-12 * np.abs(H).max() * np.abs(lam).max() + 1e-15
        assert (lam[:k] >= 0).all() and (w <= slack).all()
        assert (np.abs(w[lam[:k] > 0]) <= slack).all()


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_a_thin_rod_in_a_gain_of_four_decades_is_projected_inside_in_a_few_cuts(backend):
    """A body with its mass on a line (two zero eigenvalues of J, the estimate just outside
    along both) in a diagonal gain spanning four decades, as a 20 s Kinova run gives: the
    dual QP must meet each cut to the set's tolerance, not to the metric's scale (then it
    called the cut met 2x outside the tolerance and repeated it up to the cut limit)."""
    if backend == "numba":
        pytest.importorskip("numba")
    from visadapt._numerics.jit import backend as kernels

    y = np.array([0.37385, 1.5151e-08, -2.5136e-09, -2.2618e-02, 2.1310e-03, -1.2498e-10,
                  2.1310e-03, -4.4422e-07, 7.3447e-08, -1.5126e-07])
    gamma = np.diag([5.7526e3, *[1.0214e4] * 3, *[1.8134e4] * 5, 3.044])
    m_max, L2 = np.array([4.37]), np.array([1.7754646])
    J = np.empty((4, 4))
    pseudo_inertia(y, J)
    assert np.sum(np.linalg.eigvalsh(J) < -TOL * m_max[0] * L2[0]) == 2  # outside, two ways
    x = y.copy()
    cuts = kernels("visadapt.adaptation.consistency", backend).project_consistent(
        x, gamma, m_max, L2, 200, TOL)
    pseudo_inertia(x, J)
    assert np.linalg.eigvalsh(J)[0] >= -TOL * m_max[0] * L2[0]
    assert cuts <= 10 and np.abs(x - y).max() < 1e-6


def test_an_estimate_inside_is_left_as_it_is():
    dyn, cs = panda_set()
    a = 0.7 * dyn.true_parameters()
    assert np.array_equal(cs.project(a, _gain(dyn.p, 9)), a)


def test_base_coordinates_are_refused():
    robot = load_robot("ur5", features=[[0.0, 0.0, 0.1]])
    with pytest.raises(InvalidParameterization, match="full coordinates"):
        ConsistentSet(DynamicRegressor(robot.model))


def test_robust_torque_laws_keep_their_estimates_consistent_and_paper_mode_does_not_project():
    from visadapt.experiments.scenarios.generic import EstimateErrors, arm_scenario

    robot = load_robot("panda", features=[[0.0, 0.0, 0.1]])
    sc = arm_scenario(robot, duration=1.0, errors=EstimateErrors(coordinates="full"))
    assert sc.dynamics.coordinates == "full" and sc.dynamics.names[9] == "panda_link1.Izz"
    ctrl = sc.controller("transpose-jacobian")
    x0 = sc.camera.project(robot.feature_positions(sc.q0)).ravel()
    state = ctrl.begin(0.0, q=sc.q0, x=x0, x_d=x0)
    assert ctrl.initial_state().project is None and state.project is not None
    cs = state.project.set
    rates = np.zeros(state.estimates.size)
    rates[9] = -10.0  # panda_link1.Izz driven far below zero
    after = state.advance(rates, 0.1)
    a_d = after.estimates[:ctrl.p]
    assert cs.contains(a_d) and not cs.contains((state.estimates + 0.1 * rates)[:ctrl.p])
    assert np.array_equal(after.estimates[ctrl.p:], state.estimates[ctrl.p:])  # kinematic part untouched
    paper = arm_scenario(robot, duration=1.0, mode="paper",
                         errors=EstimateErrors(coordinates="full")).controller("transpose-jacobian")
    assert paper.dynamics.coordinates == "full"
    assert paper.begin(0.0, q=sc.q0, x=x0, x_d=x0).project is None


def test_full_coordinate_gains_are_sized_over_the_workspace_not_the_start():
    import pinocchio as pin

    from visadapt.laws.tuning import dynamic_adaptation_gain, sizing_configurations

    robot = load_robot("z1", features=[[0.0, 0.0, 0.1]])
    dyn = DynamicRegressor(robot.model, coordinates="full")
    data = robot.model.createData()
    poses = [(q, pin.crba(robot.model, data, q).copy()) for q in sizing_configurations(robot)]
    dq = np.full(robot.nv, 0.2)
    gains = []
    for q0 in sizing_configurations(robot, n=2, seed=5):
        M = pin.crba(robot.model, data, q0).copy()
        gains.append(np.diag(dynamic_adaptation_gain(dyn, q0, M, dq, 10.0, 3e3, poses=poses)))
        at_start = np.diag(dynamic_adaptation_gain(dyn, q0, M, dq, 10.0, 3e3))
        assert not np.allclose(at_start, gains[-1])  # the start pose alone: another metric
    assert np.array_equal(gains[0], gains[1])


def test_a_scenario_file_chooses_full_dynamic_coordinates():
    from visadapt.errors import ScenarioError
    from visadapt.experiments.scenarios.config import scenario_from_dict

    sc, _ = scenario_from_dict({"robot": {"name": "ur5"}, "unknowns": {"dynamics": "full"},
                                "run": {"duration": 1.0}})
    assert sc.dynamics.coordinates == "full" and sc.dynamics.p == 60
    base, _ = scenario_from_dict({"robot": {"name": "ur5"}, "run": {"duration": 1.0}})
    assert base.dynamics.coordinates == "base"
    with pytest.raises(ScenarioError, match="unknowns.dynamics"):
        scenario_from_dict({"robot": {"name": "ur5"}, "unknowns": {"dynamics": "all"}})
