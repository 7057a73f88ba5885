"""Robust mode's dynamic adaptation at rest (visadapt.adaptation.rest_gravity): the gravity
regressor only, ``da_d = -Gamma_d Y_g(q)^T s``, with the published torque; moving references
run the published law bit for bit."""

import functools
from dataclasses import replace

import numpy as np
import pytest

from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.experiments.scenarios.paper import paper_scenario
from visadapt.experiments.scenarios.paper_dynamics import paper_dynamic_regressor
from visadapt.laws.state import Measurement, Reference
from visadapt.model.robot import load_robot
from visadapt.regressors.dynamic import DynamicRegressor
from visadapt.regressors.slotine_li import gravity_direction
from visadapt.runtime.trajectories import Constant
from visadapt.sim.sensors import SensorModel

SENSORS = SensorModel(noise_px=0.5, frame_period=1 / 30, latency_frames=1)


@pytest.mark.parametrize("form", ["base", "full", "user-split"])
def test_the_gravity_direction_is_the_gravity_regressor_in_every_coordinate_form(form):
    """``Y_g^T s`` from the gravity call equals ``Y_d(q, 0, 0, 0)^T s`` (the regressor's own
    assembly), in base and full coordinates and in the paper's split user coordinates, and
    differs from the full ``Y_d^T s`` at a moving state."""
    if form == "user-split":
        dyn = paper_dynamic_regressor(load_robot("paper_3dof").model)
    else:
        dyn = DynamicRegressor(load_robot("panda").model, coordinates=form)
    rng = np.random.default_rng(7)
    q = dyn.model.lowerPositionLimit + rng.random(dyn.nq) * (dyn.model.upperPositionLimit - dyn.model.lowerPositionLimit)
    dq, zeta, dzeta, s = (rng.standard_normal(dyn.nv) for _ in range(4))
    split, coordinates, kept, T, pi0 = dyn.assembly
    got = gravity_direction(dyn.gravity_call(q, dyn.raw(q, dq, zeta, dzeta)), split, coordinates, kept, T, pi0, s)
    zero = np.zeros(dyn.nv)
    want = dyn.compute(q, zero, zero, zero).T @ s
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    assert not np.allclose(got, dyn.compute(q, dq, zeta, dzeta).T @ s, rtol=1e-3)


@functools.cache
def _scenario(arm: str):
    return paper_scenario(duration=5.0).with_(mode="robust") if arm == "paper" else arm_scenario(load_robot(arm))


#: a pose the Panda holds at a set-point 20 px from its start image (q at 60 s of
#: ``scripts/long_setpoint.py --robot panda``) [rad]
HELD_POSE = np.array([0.027, -0.927, -0.007, -2.453, -0.114, 1.436, 2.321])


@functools.cache
def _held_scenario(duration: float = 2.0):
    """The Panda's scenario with a held reference (so a set-point's gains): the image of
    :data:`HELD_POSE` held from t0 there."""
    start = _scenario("panda")
    x = start.camera.project(start.robot.feature_positions(HELD_POSE), check=False).ravel()
    held = Constant(x)  # (not blended: at rest from t0)
    return arm_scenario(start.robot, duration=duration, trajectory=held).with_(q0=HELD_POSE, trajectory=held)


@functools.cache
def _controllers(arm: str, law: str):
    """``law`` on ``arm``'s scenario with the measure on and off, each with its started state
    at the start image (a step is pure: shared)."""
    sc = _scenario(arm)
    x0 = sc.camera.project(sc.robot.feature_positions(sc.q0), check=False).ravel()
    ctrls = [sc.with_(robust=replace(sc.robust, rest_gravity=on)).controller(law) for on in (True, False)]
    return tuple((c, c.begin(q=sc.q0, x=x0, x_d=x0)) for c in ctrls)


def _steps(arm_name, law, rest, t=0.1, seed=3):
    """One step of ``law`` with the measure on and off at a seeded state near the start,
    the reference at rest (or moving); the two StepResults, the controller and q."""
    sc = _scenario(arm_name)
    arm, ctrls = sc.robot, _controllers(arm_name, law)
    x0 = sc.camera.project(arm.feature_positions(sc.q0), check=False).ravel()
    rng = np.random.default_rng(seed)
    q = sc.q0 + 0.05 * rng.standard_normal(sc.q0.size)
    x = sc.camera.project(arm.feature_positions(q), check=False).ravel()
    moving = np.zeros_like(x0) if rest else rng.standard_normal(x0.size)
    meas = Measurement(t, q, rng.standard_normal(sc.dq0.size), x, rng.standard_normal(x.size))
    ref = Reference(x0 + 5.0, moving, moving)
    on, off = (ctrl.step(state, meas, ref) for ctrl, state in ctrls)
    return on, off, ctrls[0][0], q


def _rest_gain(ctrl, q):
    """The rest gain's factors g (p,) of ``ctrl`` at q, from the gravity call."""
    zero = np.zeros(ctrl.n)
    raw = ctrl.dynamics.raw(q, zero, zero, zero, np.zeros((2, ctrl.n)))
    return ctrl.rest_gravity.rest_gain(ctrl.dynamics.gravity_call(q, raw))


@pytest.mark.parametrize("law", ["inverse-jacobian", "transpose-jacobian"])
def test_at_rest_the_dynamic_rate_is_the_gravity_regressor_s_and_the_torque_the_published_one(law):
    on, off, ctrl, q = _steps("panda", law, rest=True)
    p, zero = ctrl.p, np.zeros(ctrl.n)
    Yg = ctrl.dynamics.compute(q, zero, zero, zero)
    np.testing.assert_array_equal(on.command, off.command)  # eq. 28 / 35 with the full Y_d
    np.testing.assert_array_equal(on.rates[p:], off.rates[p:])  # the kinematic rates untouched
    want = -_rest_gain(ctrl, q) * (ctrl.gain_matrices.Gamma_d @ Yg.T @ on.s)  # -G Y_g^T s
    np.testing.assert_allclose(on.rates[:p], want, rtol=1e-10, atol=1e-12 * np.abs(want).max())
    assert np.linalg.norm(off.rates[:p] - want) > 0.1 * np.linalg.norm(want)  # not the published rate


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_the_rest_gain_bounds_each_joint_s_gravity_stiffness_by_the_image_gain(backend):
    """``g_i = min(1, alpha / (gamma_i p_row max_j Y_ji^2 / k_j))``: every diagonal entry of
    ``Y diag(g gamma) Y^T`` is at most ``alpha k_j``; a coordinate already that slow keeps
    g = 1, a faster one is brought exactly to the bound; both backends agree."""
    from visadapt._numerics.jit import backend as kernels

    rng = np.random.default_rng(5)
    n, p, alpha = 7, 40, 10.0
    Y = rng.standard_normal((n, p)) * (rng.random((n, p)) < 0.6)  # exact zeros, as gravity has
    Y[0] = 0.0  # a joint gravity does not load (a vertical axis)
    k, gamma = 10.0 ** rng.uniform(-1, 2, n), 10.0 ** rng.uniform(-2, 4, p)
    g = np.empty(p)
    kernels("visadapt.adaptation.modifications", backend).rest_gain(Y, k, gamma, alpha, g)
    p_row = np.count_nonzero(Y, axis=1).max()
    stiffness = gamma * p_row * np.max(Y**2 / k[:, None], axis=0)
    assert np.all((g > 0) & (g <= 1)) and 0 < np.sum(g < 1) < p
    np.testing.assert_array_equal(g[stiffness <= alpha], 1.0)
    np.testing.assert_allclose((g * stiffness)[stiffness > alpha], alpha, rtol=1e-12)
    assert np.all(np.diag(Y @ np.diag(g * gamma) @ Y.T) <= alpha * k * (1 + 1e-12))
    assert np.any(np.diag(Y @ np.diag(gamma) @ Y.T) > alpha * k)  # without it, above


def test_the_rest_gain_acts_on_a_set_point_s_gains_at_the_held_pose_only():
    """A held set-point's Gamma_d (sized at its small typical speed) exceeds the bound at the
    held pose (some g < 1, down to 1e-4 and below); a circle's holds it at its start (g = 1);
    a controller without the measure has no rest gain."""
    held = _held_scenario()
    ctrl = held.controller("inverse-jacobian")
    g = _rest_gain(ctrl, HELD_POSE)
    assert g.min() < 1e-3 and np.median(g) == 1.0
    np.testing.assert_array_equal(_rest_gain(_controllers("panda", "inverse-jacobian")[0][0], _scenario("panda").q0), 1.0)
    off = held.with_(robust=replace(held.robust, rest_gravity=False)).controller("inverse-jacobian")
    assert ctrl.rest_gravity.limited and not off.rest_gravity.limited


def test_the_paper_arm_s_split_user_coordinates_adapt_on_their_gravity_copy_at_rest():
    on, off, ctrl, q = _steps("paper", "inverse-jacobian", rest=True)
    p, zero = ctrl.p, np.zeros(ctrl.n)
    want = -ctrl.gain_matrices.Gamma_d @ ctrl.dynamics.compute(q, zero, zero, zero).T @ on.s
    np.testing.assert_array_equal(on.command, off.command)
    np.testing.assert_allclose(on.rates[:p], want, rtol=1e-10, atol=1e-12 * np.abs(want).max())


def test_a_moving_reference_and_the_start_instant_take_the_published_rate():
    for rest, t in ((False, 0.1), (True, 0.0)):  # moving; at rest at t0 (every blend starts so)
        on, off, _, _ = _steps("panda", "inverse-jacobian", rest=rest, t=t)
        np.testing.assert_array_equal(on.rates, off.rates)


def test_a_moving_reference_runs_the_published_law_bit_for_bit():
    """A circle blended in from the start image (its rates are 0 at t0 only): the measure on
    and off give the same run to the last bit, so every circle table stays valid."""
    sc = _scenario("panda")
    runs = [run(sc.with_(robust=replace(sc.robust, rest_gravity=on)), "transpose-jacobian", sensors=SENSORS,
                duration=0.2) for on in (True, False)]
    for name in ("q", "tau", "estimates"):
        np.testing.assert_array_equal(getattr(runs[0], name), getattr(runs[1], name))


@pytest.mark.slow
def test_at_a_held_image_the_coordinates_gravity_does_not_see_stay_put_and_the_error_holds():
    """The Panda holding its start image (at rest from t0) for 3 s under 0.5 px noise. The
    coordinates without a gravity column (inertias about the joint axes and the like: 0 in
    Y_g at every pose) do not move at all after the first step with the measure; without it
    they wander (measured: one over a range of 3.3 in 4 s). The image error over the last 1 s
    is about the same: the gravity loop's integral action is kept."""
    start = _scenario("panda")
    x0 = start.camera.project(start.robot.feature_positions(start.q0), check=False).ravel()
    sc = arm_scenario(start.robot, duration=3.0, trajectory=Constant(x0))
    zero = np.zeros(start.robot.nv)
    Yg = np.vstack([sc.dynamics.compute(q, zero, zero, zero) for q in (sc.q0, sc.q0 + 0.3)])
    blind = np.abs(Yg).max(axis=0) < 1e-12 * np.abs(Yg).max()
    assert 5 <= blind.sum() < blind.size
    spread, rms = [], []
    for on in (True, False):
        res = run(sc.with_(robust=replace(sc.robust, rest_gravity=on)), "inverse-jacobian", sensors=SENSORS)
        assert res.status == "ok"
        spread.append(np.ptp(res.a_d_hat[1:, blind], axis=0).max())
        rms.append(np.sqrt(np.mean(res.error_norm[res.t >= 2.0] ** 2)))
    assert spread[0] == 0.0 and spread[1] > 0.05, spread
    assert rms[0] < 1.2 * rms[1] and rms[0] < 0.6, rms


@pytest.mark.slow
def test_at_a_held_pose_a_set_point_s_gravity_estimates_stop_chattering_between_their_bounds():
    """The Panda at a held pose under 0.5 px noise with a set-point's gains, 2 s. Without the
    rest gain (g = 1, measured with ``RestGravity.rest_gain`` returning ones) the gravity loop
    chatters at about 100 Hz and ``panda_link4.mx`` spans its whole box over the last 1 s
    (1.85, the box's width), at 0.75 px RMS; with it the estimate moves by less than 1 % of
    that and the error is no larger."""
    sc = _held_scenario()
    i = sc.dynamics.names.index("panda_link4.mx")
    centre, half = sc.controller("inverse-jacobian").leak_sets[0][:, i]
    res = run(sc, "inverse-jacobian", sensors=SENSORS, duration=2.0)
    assert res.status == "ok"
    late = res.t >= 1.0
    span = np.ptp(res.a_d_hat[late, i])
    assert span < 0.01 * 2 * half, (span, 2 * half)
    assert np.sqrt(np.mean(res.error_norm[late] ** 2)) < 0.8
