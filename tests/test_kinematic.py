"""The kinematic law's servo lead (eq. 39 with ``servo_time_constant``): T = 0 is eq. 39 bit for
bit, T > 0 commands dq_r + T ddq_r with ddq_r eq. 23's exact rate and the estimate rates
unchanged, a lagging servo is tracked as an ideal one, and every bad value is a one-line error."""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
import pytest
from conftest import step_inputs

from visadapt.cli.main import main
from visadapt.errors import InvalidGain, InvalidTiming, ScenarioError
from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.config import scenario_from_dict
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.laws import KinematicController
from visadapt.laws.kinematic import check_servo_time_constant
from visadapt.model.robot import load_robot
from visadapt.regressors import unknowns as P
from visadapt.regressors.image import ImageRegressor
from visadapt.sim.plant import identify_servo_lag


@functools.cache
def scenario(duration=2.0):
    """The paper's arm in robust mode, its circle task, 5 ms control and RK4 steps (the lag's
    RK4 at h / T = 1/60 is exact to ~1e-10)."""
    return arm_scenario(load_robot("paper_3dof"), duration=duration, mode="robust", seed=0,
                        control_period=0.005, integrator_step=0.005)


def _true_image(sc, q, dq):
    """True image points and velocities (2N,) [px, px/s] at (q, dq)."""
    x = sc.camera.project(sc.robot.feature_positions(q)).ravel()
    h = 1e-6
    xp = sc.camera.project(sc.robot.feature_positions(pin.integrate(sc.robot.model, q, h * dq))).ravel()
    xm = sc.camera.project(sc.robot.feature_positions(pin.integrate(sc.robot.model, q, -h * dq))).ravel()
    return x, (xp - xm) / (2 * h)


def _started(sc, T, q, x, backend="numpy"):
    ctrl = sc.with_(servo_time_constant=T).controller("kinematic", backend=backend)
    ctrl.start(0.0, q=q, x=x, x_d=sc.trajectory(0.0)[0])
    return ctrl


def test_zero_time_constant_is_eq39_and_the_lead_adds_T_times_eq23():
    """T = 0: command == dq_r exactly, no ddq_r (eq. 39 as before). T > 0: the same dq_r, s and
    estimate rates (the adaptation is eq. 39's), command = dq_r + T ddq_r (the compiled kernel
    and the generic kinematics route as the numpy fused one), and ddq_r is the rate of dq_r along the flow (a central difference,
    estimates moving with their rates)."""
    sc = scenario()
    q, dq, t = sc.q0, np.array([0.2, -0.3, 0.25]), 0.7
    x, dx = _true_image(sc, q, dq)
    ideal, led = _started(sc, 0.0, q, x), _started(sc, 0.25, q, x)
    inputs = step_inputs(q, dq, x, dx, sc.trajectory(t))
    a, b = ideal.step(t, **inputs), led.step(t, **inputs)
    assert a.ddq_r is None and np.array_equal(a.command, a.dq_r)
    assert np.array_equal(a.dq_r, b.dq_r) and np.array_equal(a.rates, b.rates)
    assert np.array_equal(a.s, b.s)
    np.testing.assert_allclose(b.command, b.dq_r + 0.25 * b.ddq_r, rtol=0, atol=1e-15)
    assert np.abs(b.ddq_r).max() > 1e-3
    compiled = _started(sc, 0.25, q, x, backend="numba").step(t, **inputs)
    np.testing.assert_allclose(compiled.command, b.command, rtol=1e-10, atol=1e-12)
    image = ImageRegressor(sc.robot, P.camera_generic(), P.kinematics_generic(sc.robot))
    image.kin.fused_available = lambda: False  # the generic route: feature rates from Python
    generic = _started(sc.with_(image=image), 0.25, q, x)
    generic.set_estimates(led.estimates)
    np.testing.assert_allclose(generic.step(t, **inputs).command, b.command, rtol=1e-10, atol=1e-12)
    h, est = 1e-5, led.estimates.copy()

    def dq_r_at(k):
        qq = pin.integrate(sc.robot.model, q, k * dq)
        xx, dxx = _true_image(sc, qq, dq)
        led.set_estimates(est + k * b.rates)
        return led.step(t + k, **step_inputs(qq, dq, xx, dxx, sc.trajectory(t + k))).dq_r

    fd = (dq_r_at(h) - dq_r_at(-h)) / (2 * h)
    assert np.abs(b.ddq_r - fd).max() < 1e-4 * np.abs(fd).max(), (b.ddq_r, fd)


def test_the_lead_tracks_a_lagging_servo_as_an_ideal_one():
    """A first-order servo lag of 0.3 s over 2 s: without the lead the paper arm's circle lags
    (s stays near -T ddq_r, the image error about ten times the ideal servo's over the last
    0.5 s); with T declared s decays as exp(-t/T) and the error is the ideal servo's. The run's
    log gives the lag back (:func:`~visadapt.sim.plant.identify_servo_lag`)."""
    sc = scenario()

    def tail(res):
        e = np.linalg.norm(np.asarray(res.x) - np.asarray(res.x_d), axis=1)
        last = np.asarray(res.t) > res.t[-1] - 0.5
        return float(np.sqrt(np.mean(e[last] ** 2))), float(np.abs(np.asarray(res.s)[last]).max())

    ideal, _ = tail(run(sc, "kinematic"))
    log = run(sc, "kinematic", servo_lag=0.3)
    lagging, s_lagging = tail(log)
    # the lag identified from the run's own log (commands held over a period, velocities measured)
    assert identify_servo_lag(log.dq_cmd[:-1], log.dq, sc.control_period) == pytest.approx(0.3, rel=1e-6)
    led, s_led = tail(run(sc.with_(servo_time_constant=0.3), "kinematic", servo_lag=0.3))
    assert lagging > 3.0 * ideal
    assert led < 1.05 * ideal
    assert s_led < 0.02 * s_lagging


@pytest.mark.parametrize("value, error, match", [
    (-0.1, InvalidGain, ">= 0"), (float("nan"), InvalidGain, ">= 0"), (float("inf"), InvalidGain, ">= 0"),
    ("fast", InvalidGain, "number"), (True, InvalidGain, ">= 0"),
    (0.001, InvalidTiming, "below the control period 0.005 s")])
def test_bad_time_constants_are_one_line_errors(value, error, match):
    with pytest.raises(error, match=match) as info:
        scenario().with_(servo_time_constant=value)
    assert "\n" not in str(info.value)
    if error is InvalidGain:
        with pytest.raises(InvalidGain, match="servo_time_constant"):
            KinematicController(scenario().image, a_z_hat=scenario().a_z_hat0,
                                a_zperp_hat=scenario().a_zperp_hat0, servo_time_constant=value)


def test_paper_mode_refuses_the_lead_and_zero_or_a_period_is_accepted():
    sc = scenario()
    assert check_servo_time_constant(0.0, 0.005) == 0.0 and check_servo_time_constant(0.005, 0.005) == 0.005
    with pytest.raises(InvalidGain, match="robust-mode measure"):
        sc.with_(mode="paper", servo_time_constant=0.2)
    with pytest.raises(InvalidGain, match="robust-mode measure"):
        KinematicController(sc.image, a_z_hat=sc.a_z_hat0, a_zperp_hat=sc.a_zperp_hat0,
                            servo_time_constant=0.2)
    assert sc.with_(servo_time_constant=0.2).controller("kinematic", backend="numpy").servo_time_constant == 0.2
    assert sc.with_(servo_time_constant=0.2).controller("inverse-jacobian", backend="numpy").servo_time_constant == 0.0


def test_scenario_key_and_cli_flag(tmp_path, capsys):
    sc, _ = scenario_from_dict({"robot": {"name": "paper_3dof"},
                                "controller": {"servo_time_constant": 0.2}})
    assert sc.servo_time_constant == 0.2
    with pytest.raises(ScenarioError, match="controller.servo_time_constant"):
        scenario_from_dict({"robot": {"name": "paper_3dof"}, "controller": {"servo_time_constant": -1}})
    base = ["run", "--robot", "paper_3dof", "--controller", "kinematic", "--duration", "0.1",
            "--quiet", "--no-plots"]
    # (a run with the flag: tests/test_imperfections.py, the --servo-lag CLI test)
    assert main(base + ["--out", str(tmp_path / "b"), "--mode", "paper", "--servo-time-constant", "0.2"]) == 2
    err = capsys.readouterr().err
    assert "robust-mode measure" in err and "Traceback" not in err


def test_the_servo_loop_carries_the_lead():
    """Through a camera (the servo loop's law set-up) the kinematic law gets the declared lead;
    a torque law's set-up does not carry it."""
    from visadapt.experiments.servo_runs import law_setup

    sc = scenario().with_(servo_time_constant=0.2)
    x = sc.camera.project(sc.robot.feature_positions(sc.q0)).ravel()
    ctrl, _, _ = law_setup(sc, "kinematic").build("kinematic", sc.q0, x, sc.trajectory, sc.control_period)
    assert ctrl.servo_time_constant == 0.2
    assert "servo_time_constant" not in law_setup(sc, "inverse-jacobian").options
