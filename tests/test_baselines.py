"""Baselines: each converges in its own validity domain and fails visibly outside it.

Paper arm, paper mode, 10 s (the error settles in about 2 s). Validity domains:
calibrated model (IBVS, frozen laws), positive depth estimate (the depth-dividing law),
a good initial Jacobian (Broyden); outside them the paper's d_C^(0) = -4 m start.
"""

from __future__ import annotations

import numpy as np
import pytest

from visadapt.errors import InputError, InvalidGain, NonFiniteInput, ShapeError
from visadapt.experiments.baselines import IBVS, Broyden, DepthDividing, TorqueForm, configured
from visadapt.experiments.compare.methods import initial_jacobian, method
from visadapt.experiments.scenarios.paper import paper_scenario
from visadapt.sim import simulate

DURATION = 10.0


def _run(sc, ctrl):
    res = simulate(sc.robot, sc.camera, ctrl, sc.trajectory, sc.q0, sc.dq0, duration=sc.duration,
                   control_period=sc.control_period, integrator_step=sc.integrator_step,
                   torque_limits=False)
    return res.summary()


@pytest.fixture(scope="module")
def paper():
    return paper_scenario(duration=DURATION)


@pytest.fixture(scope="module")
def negative():
    return paper_scenario(duration=DURATION, d_c_hat=-4.0)


@pytest.fixture(scope="module")
def calibrated(paper):
    return paper.with_(a_z_hat0=paper.a_z, a_zperp_hat0=paper.a_zperp, a_d_hat0=paper.a_d)


def _ok(s, px):
    # "degraded: not converged" is the summary's word for RMS > 1 px: some cases here are
    # judged against a looser bound (still decaying at 10 s); anything else flagged fails
    assert s["status"] == "ok" or s["status"].startswith("degraded: not converged"), s["status"]
    assert s["rms_error_last_5s_px"] < px, s["rms_error_last_5s_px"]


def failed(s, px=10.0):
    assert s["status"].startswith("aborted") or s["rms_error_last_5s_px"] > px, s


def test_ibvs_converges_with_a_calibrated_camera(calibrated):
    _ok(_run(calibrated, method("ibvs").build(calibrated)), 0.05)


def test_ibvs_torque_form_converges_with_calibrated_camera_and_dynamics(calibrated):
    ctrl = method("ibvs-torque").build(calibrated)
    assert ctrl.command_kind == "torque" and ctrl.name == "ibvs-torque"
    _ok(_run(calibrated, ctrl), 0.05)


def test_ibvs_wrong_camera_leaves_an_error_and_negative_depth_diverges(paper, negative):
    s = _run(paper, method("ibvs").build(paper))
    assert not s["status"].startswith("aborted") and 0.5 < s["rms_error_last_5s_px"] < 5.0  # bounded, not zero
    failed(_run(negative, method("ibvs").build(negative)))
    # the true depth (an oracle) removes the sign flip
    assert not _run(negative, method("ibvs-true-depth").build(negative))["status"].startswith("aborted")


def test_depth_dividing_converges_with_positive_depth_estimate(paper):
    for name in ("depth-dividing", "depth-dividing-torque"):
        _ok(_run(paper, method(name).build(paper)), 1.0)


def test_depth_dividing_fails_from_negative_depth_and_projection_rescues_it(negative):
    for name in ("depth-dividing", "depth-dividing-torque"):
        s = _run(negative, method(name).build(negative))
        failed(s)
        assert s["estimated_depth_range_m"][1] < 0.0  # never recovered a positive depth
    s = _run(negative, method("depth-dividing-projected").build(negative))
    _ok(s, 1.5)
    assert s["estimated_depth_range_m"][1] > 0.0


def test_paper_law_converges_where_the_depth_dividing_law_fails(negative):
    _ok(_run(negative, negative.controller("kinematic")), 1.5)  # still decaying at 10 s


def test_broyden_converges_from_a_good_jacobian_and_fails_from_a_flipped_one(paper, negative):
    _ok(_run(paper, method("broyden-true-init").build(paper)), 0.2)
    failed(_run(negative, method("broyden").build(negative)))


def test_calibrated_laws_beat_frozen_ones(paper):
    for kind in ("inverse-jacobian", "kinematic"):
        cal = _run(paper, method(f"{kind}-calibrated").build(paper))
        frz = _run(paper, method(f"{kind}-frozen").build(paper))
        _ok(cal, 0.02)
        assert frz["rms_error_last_5s_px"] > 20 * cal["rms_error_last_5s_px"]


def test_frozen_controller_has_zero_rates_and_its_name(paper):
    c = configured("kinematic", "frozen", paper.image, paper.dynamics, paper.gains,
                   a_z_hat=paper.a_z_hat0, a_zperp_hat=paper.a_zperp_hat0, a_d_hat=paper.a_d_hat0,
                   a_z=paper.a_z, a_zperp=paper.a_zperp, a_d=paper.a_d)
    assert c.name == "kinematic-frozen"
    x0 = paper.camera.project(paper.robot.feature_positions(paper.q0)).ravel()
    xd, dxd, ddxd = paper.trajectory(0.0)
    out = c.step(0.0, q=paper.q0, dq=np.zeros(3), x=x0, dx=np.zeros(2), x_d=xd, dx_d=dxd,
                 ddx_d=ddxd)
    assert np.all(out.rates == 0.0) and np.linalg.norm(out.command) > 0
    with pytest.raises(InputError):
        configured("kinematic", "thawed", paper.image, paper.dynamics, paper.gains,
                   a_z_hat=paper.a_z_hat0, a_zperp_hat=paper.a_zperp_hat0, a_d_hat=None,
                   a_z=paper.a_z, a_zperp=paper.a_zperp, a_d=paper.a_d)


def test_steps_are_pure_and_checked(paper):
    x0 = paper.camera.project(paper.robot.feature_positions(paper.q0)).ravel()
    xd, dxd, ddxd = paper.trajectory(0.0)
    kw = dict(q=paper.q0, dq=np.array([0.1, -0.2, 0.3]), x=x0, dx=np.array([1.0, -2.0]), x_d=xd,
              dx_d=dxd, ddx_d=ddxd)
    for name in ("ibvs", "ibvs-torque", "depth-dividing-projected", "depth-dividing-torque",
                 "broyden"):
        c = method(name).build(paper)
        est = c.estimates
        a, b = c.step(0.0, **kw), c.step(0.0, **kw)
        np.testing.assert_array_equal(a.command, b.command)
        np.testing.assert_array_equal(a.rates, b.rates)
        np.testing.assert_array_equal(c.estimates, est)
        assert a.rates.shape == est.shape
        with pytest.raises(ShapeError):
            c.step(0.0, **{**kw, "x": np.zeros(3)})
        with pytest.raises(NonFiniteInput):
            c.step(0.0, **{**kw, "dq": np.array([np.nan, 0, 0])})


def test_torque_form_reference_acceleration_is_the_time_derivative(paper):
    """ddq_r of the torque form equals d/dt dq_r along a closed-loop run (finite difference
    of the recorded reference, at the control period)."""
    ctrl = method("depth-dividing-torque").build(paper)
    x0 = paper.camera.project(paper.robot.feature_positions(paper.q0)).ravel()
    xd, dxd, ddxd = paper.trajectory(0.3)
    dq = np.array([0.2, -0.1, 0.15])
    dx = initial_jacobian(paper, true=True) @ dq
    kw = dict(q=paper.q0, dq=dq, x=x0, dx=dx, x_d=xd, dx_d=dxd, ddx_d=ddxd)
    out = ctrl.step(0.3, **kw)
    h = 1e-4
    import pinocchio as pin

    est = ctrl.estimates
    ctrl.set_estimates(est + h * out.rates)
    nxt = ctrl.step(0.3 + h, q=pin.integrate(paper.robot.model, paper.q0, h * dq), dq=dq,
                    x=x0 + h * dx, dx=dx, x_d=xd + h * dxd, dx_d=dxd + h * ddxd, ddx_d=ddxd)
    np.testing.assert_allclose((nxt.dq_r - out.dq_r) / h, out.ddq_r, rtol=1e-2, atol=1e-3)


def test_bad_options_raise_typed_errors(paper):
    with pytest.raises(InputError):
        IBVS(paper.image, a_z_hat=paper.a_z_hat0, a_zperp_hat=paper.a_zperp_hat0, alpha=1.0,
             depth="guessed")
    with pytest.raises(InputError):
        IBVS(paper.image, a_z_hat=paper.a_z_hat0, a_zperp_hat=paper.a_zperp_hat0, alpha=1.0,
             depth="true")
    with pytest.raises(InvalidGain):
        DepthDividing(paper.image, a_z_hat=paper.a_z_hat0, a_zperp_hat=paper.a_zperp_hat0,
                      alpha=1.0, Gamma_z=0.0, Gamma_perp=0.0, depth_scale=1.0, z_min=-1.0)
    with pytest.raises(InvalidGain):
        Broyden(np.eye(2, 3), 3, alpha=-1.0)
    with pytest.raises(ShapeError):
        Broyden(np.ones(3), 3, alpha=1.0)
    with pytest.raises(InputError):
        method("nonexistent")
    ibvs = IBVS(paper.image, a_z_hat=paper.a_z_hat0, a_zperp_hat=paper.a_zperp_hat0, alpha=1.0)
    with pytest.raises(InvalidGain):
        TorqueForm(ibvs, paper.dynamics, a_d_hat=paper.a_d_hat0, K=-1.0)
