"""The start certificate (visadapt.laws.rank_certificate) and a closed loop with the bounded
estimates on."""

from __future__ import annotations

import numpy as np
import pytest

from visadapt.adaptation.parameter_sets import Tolerances
from visadapt.errors import UncertifiedStart
from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.generic import EstimateErrors, arm_scenario
from visadapt.laws.rank_certificate import _sigma, affine_jacobian, certify
from visadapt.model.robot import load_robot

LOOSE = Tolerances(focal=0.9, principal_point=1.0, position=0.5, angle_deg=60.0, translation=0.9)


def _start(sc):
    x0 = sc.camera.project(sc.robot.feature_positions(sc.q0)).ravel()
    return sc.q0, x0, sc.trajectory(0.0)[0]


@pytest.mark.parametrize("arm", ["panda", "ur5"])
def test_the_nominal_set_ups_are_certified(arm):
    sc = arm_scenario(load_robot(arm), duration=5.0)
    ctrl = sc.controller("kinematic", backend="numpy")
    q, x, x_d = _start(sc)
    state = ctrl.begin(0.0, q=q, x=x, x_d=x_d)  # does not raise
    cert = certify(ctrl, sc.parameter_set, (q, x, x_d), sc.robust.damping_rel)
    assert cert.bound == pytest.approx(state.rank_loss)
    assert cert.physical >= cert.bound and cert.box <= cert.physical


def test_a_set_up_it_cannot_certify_is_refused_with_one_typed_line():
    sc = arm_scenario(load_robot("panda"), duration=5.0, errors=EstimateErrors(tolerances=LOOSE))
    ctrl = sc.controller("kinematic", backend="numpy")
    q, x, x_d = _start(sc)
    with pytest.raises(UncertifiedStart, match="below the rank-loss bound 16.2") as info:
        ctrl.begin(0.0, q=q, x=x, x_d=x_d)
    assert "\n" not in str(info.value) and "Tolerances" in str(info.value)
    assert info.value.sigma < info.value.bound
    with pytest.raises(UncertifiedStart):  # the simulation refuses it before any step
        run(sc, "kinematic", duration=0.01, controller_options={"backend": "numpy"})


def test_the_affine_decomposition_and_the_gradient_are_exact():
    sc = arm_scenario(load_robot("panda"), duration=5.0)
    ctrl = sc.controller("kinematic", backend="numpy")
    box = sc.parameter_set
    q, x, x_d = _start(sc)
    mid = 0.5 * (x + x_d)
    centre = 0.5 * (box.lower + box.upper)
    J_c, B = affine_jacobian(ctrl, q, mid, centre)
    rng = np.random.default_rng(0)
    d = (box.upper - box.lower) * rng.uniform(-0.5, 0.5, centre.size)
    J = ctrl.image_jacobian(q, mid, mid, centre + d)
    np.testing.assert_allclose(J_c + np.tensordot(d, B, axes=1), J, rtol=1e-9, atol=1e-9 * np.abs(J).max())
    s, g = _sigma(J_c, B, d)
    for i in rng.choice(centre.size, 6, replace=False):  # central differences of sigma_min
        h = 1e-6 * (box.upper[i] - box.lower[i])
        e = np.zeros_like(d)
        e[i] = h
        fd = (_sigma(J_c, B, d + e)[0] - _sigma(J_c, B, d - e)[0]) / (2 * h)
        assert fd == pytest.approx(g[i], rel=1e-5, abs=1e-9 * abs(s) / h)


@pytest.mark.slow
def test_a_closed_loop_converges_with_the_estimates_projected_onto_the_box():
    sc = arm_scenario(load_robot("paper_3dof"), duration=6.0)
    res = run(sc, "kinematic")
    assert res.status == "ok", res.status
    assert res.summary()["rms_error_last_5s_px"] < 1.0
    box = sc.parameter_set
    est = np.asarray(res.estimates)  # (T, m1 + m2): the kinematic law has no a_d
    assert np.all((est >= box.lower) & (est <= box.upper))  # projected at every instant
