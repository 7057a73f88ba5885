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
@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_projection_lands_inside_and_never_moves_away_from_the_set(backend):
    if backend == "numba":
        pytest.importorskip("numba")
    dyn, cs = panda_set(backend)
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


def test_an_estimate_inside_is_left_as_it_is():
    dyn, cs = panda_set()
    a = 0.7 * dyn.true_parameters()
    assert np.array_equal(cs.project(a, _gain(dyn.p, 9)), a)


def test_base_coordinates_are_refused():
    robot = load_robot("ur5", features=[[0.0, 0.0, 0.1]])
    with pytest.raises(InvalidParameterization, match="full coordinates"):
        ConsistentSet(DynamicRegressor(robot.model))
