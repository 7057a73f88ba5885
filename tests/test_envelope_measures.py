"""Issue 12's robust measures for real cameras and drives: each one active where it should
be, converging with it, and absent from paper mode."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from visadapt.experiments.envelope import Cell, build
from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.laws.stage_records import DEAD_ZONE
from visadapt.laws.tuning import dynamic_adaptation_gain
from visadapt.model.robot import load_robot


def test_dynamic_gain_is_bounded_at_one_moving_state_per_joint():
    """Every parameter's Gamma_d keeps Y Gamma_d Y^T <= kappa_d omega_k^2 M on the diagonal
    also when a single joint moves (UR5: the typical state alone gave 1.7e7 on a wrist
    inertia, whose estimate noise then drove to 3400 kg m^2)."""
    sc = arm_scenario(load_robot("ur5", features=[[0.0, 0.0, 0.1]]), duration=1.0)
    G = np.diag(sc.gains.Gamma_d)
    assert G.max() < 1e4 and G.min() > 0
    M = pin.crba(sc.robot.model, sc.robot.model.createData(), sc.q0)
    rate2 = 0.3 * 100.0**2
    for j in range(sc.robot.nv):
        e = np.zeros(sc.robot.nv)
        e[j] = 0.1
        Y = sc.dynamics(sc.q0, e, e, 10.0 * e)
        S = np.einsum("ji,i,ji->j", Y, G, Y)
        assert np.all(S <= rate2 * np.diag(M) * (1 + 1e-9))
    # an explicit joint speed only adds states: never a larger gain
    Gs = dynamic_adaptation_gain(sc.dynamics, sc.q0, M, np.zeros(sc.robot.nv), 10.0, rate2,
                                 joint_speed=0.5)
    assert np.diag(Gs).max() < 1e4


def test_physical_bounds_hold_every_arm_and_fold_like_the_base_parameters():
    """|a_i| <= its physical bound for the true arm (by a wide margin), a base parameter's
    bound is the folded sum of its full parameters', user coordinates have none."""
    from visadapt.regressors.dynamic import DynamicRegressor
    from visadapt.regressors.inertial import arm_size, physical_bounds

    robot = load_robot("z1")
    d = DynamicRegressor(robot.model)
    b = d.physical_bounds()
    assert np.all(np.abs(d.true_parameters()) <= 0.2 * b)
    full = physical_bounds(robot.model, 2.0)
    M, L = arm_size(robot.model)
    assert full[:10] == pytest.approx(2.0 * M * L ** np.array([0, 1, 1, 1, 2, 2, 2, 2, 2, 2]))
    assert d.physical_bounds(2.0) == pytest.approx(np.abs(d.base_map) @ full)
    user = DynamicRegressor(robot.model, T=np.eye(d.n_full)[:, d.kept[:3]])
    assert user.physical_bounds() is None


def test_a_parameter_no_sizing_state_excites_gets_a_capped_gain(monkeypatch):
    """Z1, feature 10 cm in front: link03.Ixx's regressor column is ~0.006 at the start
    pose, so the excitation rule alone gave it Gamma_d = 2.2e7 (3.6e6 x the median,
    normalised by the squared physical bound); camera noise then swung its estimate by
    thousands and the torque stop ended the inverse-Jacobian run at 38.4 s (before the
    observer's velocity-error state; the transpose law's 120 s run still ends so without the
    cap). The cap holds it at GAIN_SPREAD x the median and its estimate within a few kg m^2
    (without: about 100 within 40 s); other arms are not capped."""
    import visadapt.laws.tuning as tuning

    cell = Cell(robot="z1", controller="inverse-jacobian", mode="robust", camera_hz=30.0,
                latency_frames=2, noise_px=1.0, dropout=0.05, duration=40.0,
                features="0,0,0.1")
    sc, sensors = build(cell)
    G = np.diag(sc.gains_for("inverse-jacobian").Gamma_d)
    b = sc.dynamics.physical_bounds()
    g = G / b**2
    i = sc.dynamics.names.index("link03.Ixx")
    assert g[i] == pytest.approx(tuning.GAIN_SPREAD * np.median(g), rel=1e-9)
    assert np.sum(g >= tuning.GAIN_SPREAD * np.median(g) * (1 - 1e-9)) == 1
    res = run(sc, "inverse-jacobian", sensors=sensors)
    assert res.status == "ok", res.status
    assert res.summary()["rms_error_last_5s_px"] < 1.0
    assert np.abs(res.a_d_hat[:, i]).max() < 10.0
    monkeypatch.setattr(tuning, "GAIN_SPREAD", np.inf)  # the rule off: the old abort
    sc_off, _ = build(cell)
    sc_off = sc_off.with_(robust=replace(sc_off.robust, inertial_tolerance=0.0))  # no dynamic box either
    assert np.diag(sc_off.gains_for("inverse-jacobian").Gamma_d)[i] > 1e7
    res_off = run(sc_off, "inverse-jacobian", sensors=sensors)
    assert np.abs(res_off.a_d_hat[:, i]).max() > 5 * np.abs(res.a_d_hat[:, i]).max() + 30.0
    panda = arm_scenario(load_robot("panda", features=[[0.0, 0.0, 0.1]]), duration=1.0)
    monkeypatch.setattr(tuning, "GAIN_SPREAD", 1e4)
    assert np.array_equal(arm_scenario(load_robot("panda", features=[[0.0, 0.0, 0.1]]),
                                       duration=1.0).gains.Gamma_d, panda.gains.Gamma_d)


def test_noisy_camera_no_longer_trips_the_ur5_wrist_torque():
    """UR5, inverse-Jacobian, 30 Hz, 2 frames, 1 px noise: the torque stop ended this cell at
    4.1 s (wrist joint 4 commanded > 10 x its 28 N m); with the bounded Gamma_d it runs
    within the effort limits."""
    sc, sensors = build(Cell(robot="ur5", controller="inverse-jacobian", mode="robust",
                             camera_hz=30.0, latency_frames=2, noise_px=1.0, duration=8.0))
    res = run(sc, "inverse-jacobian", sensors=sensors)
    s = res.summary()
    assert res.status == "ok", res.status
    assert s["peak_command_over_limit"] < 1.0
    assert s["rms_error_last_5s_px"] < 3.0


def _trajectory(t):
    """x_d = [sin t, t^2] (a smooth 1-point reference)."""
    return (np.array([np.sin(t), t * t]), np.array([np.cos(t), 2 * t]),
            np.array([-np.sin(t), 2.0]))


def test_governor_is_the_reference_itself_until_a_command_nears_the_limit():
    from visadapt.sim.governor import ReferenceGovernor

    gov = ReferenceGovernor(_trajectory, [10.0, 10.0], period=0.01, start=0.9)
    for k in range(50):
        t = 0.01 * k
        for a, b in zip(gov(t), _trajectory(t), strict=True):
            assert np.array_equal(a, b)
        gov.observe(np.array([8.9, -3.0]))  # below 0.9 x the limit
    assert gov.describe()["slowed_steps"] == 0


def test_governor_slows_under_saturation_with_exact_derivatives_and_resumes():
    """A command at the limit: the rate falls towards 0 and the reference falls behind;
    dx_d and ddx_d are the derivatives of the x_d handed out; below the limit it resumes."""
    from visadapt.sim.governor import ReferenceGovernor

    T = 0.001
    gov = ReferenceGovernor(_trajectory, [10.0], period=T, start=0.9)
    xs, dxs, ddxs = [], [], []
    for k in range(3000):
        x, dx, ddx = gov(k * T)
        xs.append(x)
        dxs.append(dx)
        ddxs.append(ddx)
        gov.observe(np.array([12.0 if k < 1500 else 1.0]))
    xs, dxs, ddxs = map(np.array, (xs, dxs, ddxs))
    rec = gov.describe()
    assert rec["min_rate"] < 0.05 and rec["reference_delay_s"] > 0.8
    # r is linear over each period and ddx_d at an instant is its left limit: backward
    # differences over the period before it
    np.testing.assert_allclose(np.diff(xs, axis=0) / T, 0.5 * (dxs[1:] + dxs[:-1]), atol=1e-3)
    np.testing.assert_allclose(np.diff(dxs, axis=0) / T, ddxs[1:], atol=0.03)  # O(T r dr)
    assert gov.r > 0.6  # resuming (tau_up 1 s) once the command fell below the limit


def test_governor_cuts_saturation_on_the_xarm7_at_40_percent_limits():
    """xArm7, inverse-Jacobian, 30 Hz / 1 frame / 0.5 px, effort limits at 40 % (gravity
    at the start is 37 % of joint 4's): the governor halves the saturated instants of a
    10 s run and the run still converges; off by default (nothing changes without it)."""
    from dataclasses import replace

    from visadapt.runtime.options import LoopOptions

    assert LoopOptions.robust().governor == 0.0
    cell = Cell(robot="xarm7", controller="inverse-jacobian", mode="robust", camera_hz=30.0,
                latency_frames=1, noise_px=0.5, torque_scale=0.4, duration=10.0)
    sc, sensors = build(cell)
    out = {}
    for g in (0.0, 0.9):
        res = run(sc.with_(loop=replace(sc.loop, governor=g)), "inverse-jacobian",
                  sensors=sensors)
        assert res.status == "ok", res.status
        out[g] = (res.summary()["torque_saturation_events"], res.metadata["governor"],
                  res.summary()["rms_error_last_5s_px"])
    assert out[0.0][1] is None
    assert out[0.9][1]["min_rate"] < 0.8 and out[0.9][1]["reference_delay_s"] > 0.5
    assert out[0.9][0] < 0.6 * out[0.0][0], out
    assert out[0.9][2] < 1.5


def test_paper_mode_has_no_governor():
    from visadapt.sim.simulate import _governed

    class P:
        kind = "torque"
        limits = np.array([1.0])

    target = object()
    from visadapt.runtime.options import LoopOptions

    paper = LoopOptions()
    assert _governed(target, paper.governor, P(), 0.001, None) is target  # paper mode
    default = LoopOptions.robust()
    assert _governed(target, default.governor, P(), 0.001, None) is target  # default: off


def test_transpose_law_runs_the_three_point_panda_with_the_defaults():
    """The 3-point Panda's transpose-Jacobian law aborted at 1.5 s with the defaults (torque
    stop, joint 6: Gamma_d bounded at the typical state only); with the per-joint bound it
    runs within the effort limits and the error is closing."""
    from visadapt.experiments.scenarios.points import feature_points

    sc = arm_scenario(load_robot("panda", features=feature_points("3")), duration=8.0)
    res = run(sc, "transpose-jacobian")
    s = res.summary()
    assert res.status == "ok", res.status
    assert s["torque_saturation_events"] == 0
    assert s["final_error_px"] < 3.0


def test_condition_number_bound_raises_only_the_relative_damping_threshold():
    from visadapt.errors import InvalidGain
    from visadapt.laws import Robustness

    rb = Robustness()
    assert rb.thresholds(10.8, 932.0) == pytest.approx((932.0 / 30.0, 0.3 * 10.8))
    assert rb.thresholds(307.5, 457.6) == pytest.approx((0.05 * 307.5, 0.3 * 307.5))
    assert Robustness(damping_cond=0.0).thresholds(10.8, 932.0)[0] == pytest.approx(0.54)
    assert Robustness(damping_sigma=2.0).thresholds(10.8, 932.0)[0] == 2.0
    with pytest.raises(InvalidGain, match="damping_cond"):
        Robustness(damping_cond=-1.0)


def _three_point_cell(law, bounded=True, **robust):
    cell = Cell(robot="panda", controller=law, mode="robust", camera_hz=30.0, latency_frames=2,
                noise_px=1.0, features="3", duration=20.0)
    sc, sensors = build(cell)
    if not bounded:  # without the declared parameter box (its projection bounds the drift too;
        # the dynamic estimates' box is inertial_tolerance)
        sc = sc.with_(parameter_set=None)
    if robust:
        from dataclasses import replace

        sc = sc.with_(robust=replace(sc.robust, **robust))
    if robust.get("normalised_transpose") is False:  # eq. 35's scalar K1 and its Gamma_d share
        from visadapt.laws.tuning import per_law_gains

        sc = sc.with_(gains_by_controller=per_law_gains(sc.gains))
    return run(sc, law, sensors=sensors)


def test_three_point_marker_converges_with_its_weak_direction_damped():
    """3-point Panda, transpose law, 30 Hz, 2 frames, 1 px: J*^ has sigma 932 ... 10.8 (the
    marker's scale mode); without the condition-number bound the damping never acts
    (threshold 0.05 x sigma_0 = 0.54) and the law's feedback along that direction is
    sigma_min^2 K1: 2.60 px per point, with commands clipped at 1.85 x the limits; with it
    the weak direction is damped from the start: 0.79 px per point, within the limits. (The
    Gram-normalised transpose gain feeds that direction back too: the run without the bound
    is the scalar K1's.)"""
    on = _three_point_cell("transpose-jacobian")
    s = on.summary()
    assert on.status == "ok" and s["damped_steps"] > 0.9 * on.t.size
    # the bound's damping is by design, not rank loss: the run is "ok", not "degraded"
    assert s["rank_loss_steps"] == 0 and s["status"] == "ok", s["status"]
    assert s["rms_error_last_5s_px"] / np.sqrt(3) < 2.0 and s["peak_command_over_limit"] < 1.0
    off = _three_point_cell("transpose-jacobian", bounded=False, damping_cond=0.0,
                            normalised_transpose=False, inertial_tolerance=0.0)
    so = off.summary()
    assert so["damped_steps"] == 0
    assert off.status != "ok" or (so["rms_error_last_5s_px"] / np.sqrt(3) > 2.0
                                  and so["peak_command_over_limit"] > 1.0)


def test_one_point_arms_do_not_reach_the_condition_number_bound():
    """A one-point J*^ (2 x n) has a condition number of 1.2-2: the bound leaves the run as it
    was (Panda, ideal camera, 3 s: bit-identical)."""
    from dataclasses import replace

    sc = arm_scenario(load_robot("panda", features=[[0.0, 0.0, 0.1]]), duration=3.0)
    a = run(sc, "transpose-jacobian")
    b = run(sc.with_(robust=replace(sc.robust, damping_cond=0.0)), "transpose-jacobian")
    assert np.array_equal(a.tau, b.tau) and a.summary()["damped_steps"] == 0


def test_envelope_success_is_judged_per_feature_point():
    from visadapt.experiments.envelope import run_cell

    row = run_cell(Cell(robot="panda", controller="kinematic", mode="robust", camera_hz=30.0,
                        latency_frames=2, noise_px=0.0, features="3", duration=6.0))
    assert row["status"] == "ok"
    assert row["rms_per_point_px"] == pytest.approx(row["rms_error_last_5s_px"] / np.sqrt(3))
    assert row["success"] == (row["rms_per_point_px"] < 1.0)


def _observer_noise(sigma, n=4000, seed=3):
    """The observer's noise estimate on a point moving exactly as its model says, seen at
    30 Hz with Gaussian noise sigma [px per coordinate]."""
    from types import SimpleNamespace

    from visadapt.runtime.prediction import Prediction

    heard = []
    step = SimpleNamespace(z_hat=np.ones(3), J_hat=np.eye(6) * 20.0)
    pred = Prediction(1e-3, n + 10, compensate=True, tau=0.05, bias=False)
    obs = pred.initial()
    rng, dq = np.random.default_rng(seed), np.full(6, 1.0)
    for k in range(n):  # (the latest frame held between frames, as the loops hand it)
        if new := k % 33 == 0:
            frame, k_c = 20.0 * k * 1e-3 + sigma * rng.standard_normal(6), k
        _, _, obs = pred.at(obs, step, k, dq, frame, np.zeros(6), k_c)
        if new and obs.noise_px is not None:
            heard.append(obs.noise_px)
    gain = 1.0 - np.exp(-33e-3 / 0.05)
    return obs, heard, sigma * np.sqrt(gain / (2.0 - gain))


def test_observer_estimates_the_noise_of_the_point_it_hands_the_law():
    pred, heard, expected = _observer_noise(1.0)
    assert heard and heard[-1] == pred.noise_px
    assert np.median(heard[len(heard) // 2:]) == pytest.approx(expected, rel=0.25)
    quiet, _, _ = _observer_noise(0.0)
    assert quiet.noise_px < 1e-9  # no noise, an exact model: nothing to hide in a dead zone


def test_noise_dead_zone_widens_with_the_observer_noise_for_any_jacobian():
    """The zone is noise_dead_zone x sqrt(2N) x the observer's noise, for a conditioned
    (3-point) and a well-conditioned (1-point) J*^ alike; no estimate, no widening."""
    import math

    sc3, _ = build(Cell(robot="panda", controller="kinematic", mode="robust", camera_hz=30.0,
                        latency_frames=2, noise_px=1.0, features="3", duration=1.0))
    sc1 = arm_scenario(load_robot("panda", features=[[0.0, 0.0, 0.1]]), duration=1.0)
    for sc in (sc3, sc1):
        c = sc.controller("kinematic")
        x0 = sc.camera.project(sc.robot.feature_positions(sc.q0)).ravel()
        state = c.begin(0.0, q=sc.q0, x=x0, x_d=sc.trajectory(0.0)[0])
        before = c.dead_zone(state)
        noisy = state.with_image_noise(0.5)
        width = sc.robust.noise_dead_zone * math.sqrt(2 * sc.robot.n_features) * 0.5
        assert c.dead_zone(noisy) == width > before
        assert c._options(noisy)[0][DEAD_ZONE] == c.dead_zone(noisy)  # the kernel's argument
        assert before == sc.robust.dead_zone


@pytest.mark.slow
def test_noise_dead_zone_stops_the_noise_driven_drift_of_a_weak_direction():
    """3-point Panda, kinematic law, 70 s at 30 Hz / 2 frames / 1 px / 5 % dropouts: the
    depth estimates drift under noise and sigma_min(J*^) collapses (10.6 -> below 1 at 55 s,
    0.0075 by 60 s) without the noise dead zone; with it sigma_min stays above 5 (10.2) and
    the error bounded."""
    def long_run(**robust):
        cell = Cell(robot="panda", controller="kinematic", mode="robust", camera_hz=30.0,
                    latency_frames=2, noise_px=1.0, dropout=0.05, features="3", duration=70.0)
        sc, sensors = build(cell)
        if robust:
            from dataclasses import replace

            sc = sc.with_(robust=replace(sc.robust, **robust))
        return run(sc, "kinematic", sensors=sensors)

    on = long_run()
    assert on.status == "ok" and np.nanmin(on.sigma_min) > 5.0
    assert on.summary()["rms_error_last_5s_px"] / np.sqrt(3) < 1.5
    off = long_run(noise_dead_zone=0.0)
    assert np.nanmin(off.sigma_min) < 1.0


def test_drives_too_weak_for_the_default_start_get_a_start_they_can_hold():
    """xArm7 at 30 % of its effort limits: gravity alone at the default start is 37 % of
    joint 4's limit (every torque law aborted there); the envelope's torque rows start from a
    pose whose gravity is within GRAVITY_SHARE of the reduced limits. The Panda (25 %) keeps
    its start."""
    from visadapt.experiments.envelope import run_cell
    from visadapt.experiments.scenarios import start_pose
    from visadapt.sim.plant import default_torque_limits

    for name, moved in (("xarm7", True), ("panda", False)):
        robot = load_robot(name)
        sc = arm_scenario(robot, duration=1.0)
        lim = 0.3 * default_torque_limits(robot.model)
        q0 = start_pose.holdable_start(robot, sc.q0, lim)
        assert (q0 is not sc.q0) == moved
        g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q0)
        assert np.all(np.abs(g) <= (start_pose.GRAVITY_SHARE if moved else 1.0) * lim)
    row = run_cell(Cell(robot="xarm7", controller="transpose-jacobian", mode="robust",
                        camera_hz=30.0, latency_frames=1, noise_px=0.5, row="torque 30 %",
                        torque_scale=0.3))
    assert row["status"] == "ok" and row["success"], row["status"]
