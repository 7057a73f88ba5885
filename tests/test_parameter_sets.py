"""The kinematic estimates' box (visadapt.adaptation.parameter_sets): it contains the truth, and
its projection is the Gamma^-1-metric projection the proof needs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from visadapt.adaptation.parameter_sets import (
    KinematicBox,
    Tolerances,
    camera_matrix_box,
    clip_box,
    kinematic_box,
)
from visadapt.errors import InvalidParameterization, InvalidTolerance
from visadapt.experiments.scenarios.generic import EstimateErrors, arm_scenario
from visadapt.model.robot import load_robot


@pytest.fixture(scope="module")
def panda():
    return arm_scenario(load_robot("panda"), duration=5.0)


def test_the_default_scenario_box_holds_the_truth_the_estimates_and_the_sampled_systems(panda):
    box = panda.parameter_set
    assert box is not None and len(box.poses) == 4
    assert box.contains(panda.a_z, panda.a_zperp)
    assert box.contains(panda.a_z_hat0, panda.a_zperp_hat0)
    m1 = panda.a_z.size
    assert all(box.contains(a[:m1], a[m1:]) for a in box.physical)
    assert np.all(box.upper > box.lower)  # every coordinate may adapt
    assert not box.contains(3.0 * panda.a_z, 3.0 * panda.a_zperp)  # and is bounded


def test_wrong_estimates_beyond_the_tolerances_leave_the_box():
    tight = Tolerances(focal=0.02, principal_point=0.01, position=0.005, angle_deg=0.5, translation=0.01)
    sc = arm_scenario(load_robot("panda"), duration=5.0, errors=EstimateErrors(tolerances=tight))
    assert sc.parameter_set.contains(sc.a_z_hat0, sc.a_zperp_hat0)  # the box is around them
    assert not sc.parameter_set.contains(sc.a_z, sc.a_zperp)  # the truth is too far


def test_camera_matrix_box_contains_every_sampled_camera_within_the_tolerances(panda):
    cam, tol = panda.camera, Tolerances()
    lo, hi = camera_matrix_box(cam, tol)
    rng = np.random.default_rng(3)
    for _ in range(200):
        wrong = cam.perturbed(rng, 0.0, tol.position * rng.uniform(), tol.angle_deg * rng.uniform())
        K = wrong.K.copy()
        K[0, 0] *= 1 + tol.focal * rng.uniform(-1, 1)
        K[1, 2] += tol.principal_point * cam.fy * rng.uniform(-1, 1)
        H = K @ np.hstack([wrong.rotation, wrong.translation[:, None]])
        assert np.all((H >= lo - 1e-9) & (H <= hi + 1e-9))


def test_clip_is_the_gamma_metric_projection_idempotent_and_non_expansive(panda):
    box = panda.parameter_set
    lo, hi = box.lower, box.upper
    truth = np.concatenate([panda.a_z, panda.a_zperp])
    w = 1.0 / np.random.default_rng(0).uniform(0.1, 10.0, lo.size)  # W = Gamma^-1, diagonal
    rng = np.random.default_rng(1)
    t = truth.copy()
    assert clip_box(t, lo, hi) == 0 and np.array_equal(t, truth)  # the truth is unchanged
    for _ in range(50):
        y = lo + (hi - lo) * rng.uniform(-1.0, 2.0, lo.size)
        p = y.copy()
        moved = clip_box(p, lo, hi)
        assert moved == np.count_nonzero((y < lo) | (y > hi))
        again = p.copy()
        assert clip_box(again, lo, hi) == 0 and np.array_equal(again, p)  # idempotent
        # V does not increase: |P y - a|_W^2 <= |y - a|_W^2 - |P y - y|_W^2
        lhs = np.sum(w * (p - truth) ** 2)
        rhs = np.sum(w * (y - truth) ** 2) - np.sum(w * (p - y) ** 2)
        assert lhs <= rhs + 1e-9 * max(1.0, rhs)


def test_the_state_projects_the_kinematic_estimates_after_each_euler_step(panda):
    ctrl = panda.controller("kinematic", backend="numpy")
    x0 = panda.camera.project(panda.robot.feature_positions(panda.q0)).ravel()
    state = ctrl.begin(0.0, q=panda.q0, x=x0, x_d=panda.trajectory(0.0)[0])
    box = panda.parameter_set
    rates = np.zeros_like(state.estimates)
    rates[: box.lo_z.size] = 1e6  # far out of the box in one step
    out = state.advance(rates, 1e-3)
    assert np.allclose(out.estimates[: box.lo_z.size], box.hi_z)
    assert np.array_equal(out.estimates[box.lo_z.size:], state.estimates[box.lo_z.size:])


@pytest.mark.parametrize("field, value", [("focal", -0.5), ("angle_deg", 180.0), ("position", -0.1),
                                          ("translation", math.nan), ("principal_point", "x")])
def test_tolerances_are_validated_naming_the_field(field, value):
    with pytest.raises(InvalidTolerance, match=field):
        Tolerances(**{field: value})


def test_covering_tolerances_of_the_default_errors():
    tol = Tolerances.covering(0.2, 0.05, 5.0, 0.1)
    assert tol.focal == pytest.approx(0.25) and tol.principal_point == pytest.approx(0.125)
    assert tol.translation == pytest.approx(0.1 / 0.9) and tol.translation < Tolerances().translation
    with pytest.raises(InvalidTolerance, match="intrinsics"):
        Tolerances.covering(1.0, 0.05, 5.0, 0.1)


def test_a_box_that_does_not_hold_the_initial_estimates_or_has_the_wrong_size_is_refused(panda):
    box = panda.parameter_set
    shifted = KinematicBox(box.lo_z + 2 * (box.hi_z - box.lo_z) + 1.0, box.hi_z + 3 * (box.hi_z - box.lo_z) + 1.0,
                           box.lo_perp, box.hi_perp)
    with pytest.raises(InvalidParameterization, match=r"outside the declared parameter set: a_z\[0\] = .*, "
                       r"valid \[.*\] \(start inside the set, or declare wider tolerances\)"):
        panda.controller("kinematic", parameter_set=shifted, backend="numpy")
    with pytest.raises(InvalidParameterization, match="kinematic parameters"):
        panda.controller("kinematic", backend="numpy", parameter_set=KinematicBox(
            box.lo_z[:3], box.hi_z[:3], box.lo_perp, box.hi_perp))
    with pytest.raises(InvalidParameterization, match="paper mode"):
        panda.controller("kinematic", robust=None, parameter_set=box, backend="numpy")
    with pytest.raises(InvalidParameterization, match="lower bound"):
        KinematicBox(box.hi_z, box.lo_z, box.lo_perp, box.hi_perp)


def test_kinematic_box_default_translations_are_the_urdf(panda):
    a = kinematic_box(panda.image, panda.camera)  # nominal = the true camera and URDF
    assert a.contains(panda.a_z, panda.a_zperp)


def test_a_focal_tolerance_of_one_or_more_is_valid_and_keeps_the_focal_length_positive(panda):
    cam = panda.camera
    tol = Tolerances(focal=1.5, principal_point=0.0, position=0.0, angle_deg=0.0, translation=0.0)
    lo, hi = camera_matrix_box(cam, tol)
    M = np.hstack([cam.rotation, cam.translation[:, None]])
    for scale in (0.05, 1.0, 2.4):
        K = cam.K.copy()
        K[0, 0] *= scale
        K[1, 1] *= scale
        H = K @ M
        assert np.all((H >= lo - 1e-9) & (H <= hi + 1e-9))
    # H[0, j] = fx M[0, j] + u0 M[2, j] (no skew): fx in [0, 2.5 fx_0], never negative
    ends = np.array([0.0, 2.5 * cam.fx])[:, None] * M[0]
    np.testing.assert_allclose(lo[0], ends.min(0) + cam.u0 * M[2], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(hi[0], ends.max(0) + cam.u0 * M[2], rtol=1e-12, atol=1e-9)
    assert EstimateErrors(intrinsics=1.2).declared() is None  # no finite set covers it
    assert EstimateErrors().declared() == Tolerances.covering(0.2, 0.05, 5.0, 0.1)
