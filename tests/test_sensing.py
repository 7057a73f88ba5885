"""Sensing as an input: any camera rate (timestamped frames), lost frames (a random fraction
and a burst) handled by the loop (prediction, adaptation paused, counted), never raised."""

from __future__ import annotations

import numpy as np
import pytest

from visadapt.errors import InputError, InvalidTiming
from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.paper import paper_scenario
from visadapt.sim import SensorModel
from visadapt.sim.sensors import CameraSensor


def _scenario(duration=4.0):
    return paper_scenario(duration=duration)


def test_camera_rate_that_does_not_divide_the_control_rate_is_timestamped_and_held():
    cam = CameraSensor(SensorModel(frame_period=1 / 15), 0.005)  # 13.3 control periods a frame
    x = np.zeros(2)
    frames_at = []
    for k in range(400):  # 2 s
        before = cam.frames
        cam(k, x + k, x)
        if cam.frames > before:
            frames_at.append(k * 0.005)
    assert len(frames_at) == 30  # frames 0..29 in [0, 2 s)
    # each frame captured at the first instant at or after its timestamp j / 15 s
    for j, t in enumerate(frames_at):
        assert j / 15 - 1e-9 <= t < j / 15 + 0.005


def test_camera_faster_than_the_controller_delivers_the_latest_frame():
    cam = CameraSensor(SensorModel(frame_period=1 / 120, latency_frames=0), 0.01)
    for k in range(10):
        cam(k, np.array([float(k), 0.0]), np.zeros(2))
    assert cam.frames == 10  # one capture per instant (the ones in between are never seen)


def test_integer_frame_period_keeps_the_periodic_schedule():
    cam = CameraSensor(SensorModel(frame_period=0.02), 0.005)
    assert cam.frame_steps == 4
    xs = [cam(k, np.array([float(k), 0.0]), np.zeros(2))[0][0] for k in range(9)]
    assert xs == [0, 0, 0, 0, 4, 4, 4, 4, 8]


def test_dropout_burst_is_a_normal_input_counted_and_adaptation_pauses():
    sm = SensorModel(frame_period=1 / 30, latency_frames=1, dropout_burst=(1.0, 0.5))
    res = run(_scenario(), "inverse-jacobian", sensors=sm)
    s = res.summary()
    assert not s["status"].startswith("aborted"), s["status"]
    assert s["dropped_frames"] == 15  # frames 30..44 (t = 1.0 .. 1.467 s)
    missing = ~np.isfinite(res.x_meas).all(axis=1)
    assert s["measurement_missing_steps"] == int(missing.sum()) > 0
    # the estimates do not move while the measurement is missing
    rows = np.flatnonzero(missing)
    inner = rows[1:]  # estimates at row k+1 are integrated from row k's rates
    assert np.array_equal(res.estimates[inner], res.estimates[inner - 1])
    assert np.isfinite(res.x).all() and np.isfinite(res.tau).all()


@pytest.mark.parametrize("law", ["transpose-jacobian", "kinematic"])
def test_random_dropouts_never_raise(law):
    sm = SensorModel(frame_period=1 / 30, dropout=0.2, noise_px=0.2, seed=3,
                     velocity="difference")
    res = run(_scenario(3.0), law, sensors=sm)
    s = res.summary()
    assert s["dropped_frames"] > 0
    assert not s["status"].startswith("aborted"), s["status"]


def test_dropout_does_not_change_the_noise_of_arriving_frames():
    a = CameraSensor(SensorModel(noise_px=1.0, seed=5), 0.01)
    b = CameraSensor(SensorModel(noise_px=1.0, seed=5, dropout=0.5), 0.01)
    x = np.zeros(2)
    xa = [a(k, x, x)[0].copy() for k in range(50)]
    xb = [b(k, x, x)[0].copy() for k in range(50)]
    same = [np.array_equal(p, q) for p, q in zip(xa, xb, strict=True) if np.isfinite(q).all()]
    assert 0 < b.dropped < 50 and same and all(same)


@pytest.mark.parametrize("kw, err, match", [
    ({"dropout": -0.1}, InputError, r"dropout must be a fraction in \[0, 1\)"),
    ({"dropout": 1.0}, InputError, r"dropout must be a fraction in \[0, 1\)"),
    ({"dropout_burst": (1.0, 0.0)}, InputError, r"dropout_burst must be \(start >= 0, duration > 0\)"),
    ({"dropout_burst": "soon"}, InputError, r"dropout_burst"),
    ({"frame_period": 0.0}, InvalidTiming, r"frame_period must be > 0"),
])
def test_bad_sensor_settings_are_typed_errors(kw, err, match):
    with pytest.raises(err, match=match):
        SensorModel(**kw)


# -- CLI flags and scenario files ------------------------------------------------------------

def _cli(*argv):
    from visadapt.cli.main import main

    return main(list(argv))


def test_realism_flags_reach_the_run(tmp_path, capsys):
    import json

    out = tmp_path / "o"
    _cli("paper", "--controller", "kinematic", "--duration", "2", "--no-plots", "--quiet",
         "--camera-hz", "15", "--latency-frames", "1", "--dropout", "0.2",
         "--dropout-burst", "0.5,0.3", "--control-hz", "200", "--out", str(out))
    s = json.loads((out / "kinematic" / "summary.json").read_text())
    assert s["control_period_s"] == pytest.approx(0.005)
    assert s["dropped_frames"] >= 4 and s["measurement_missing_steps"] > 0


@pytest.mark.parametrize("flag, match", [
    (["--dropout", "1"], r"dropout must be a fraction in \[0, 1\)"),
    (["--dropout-burst", "x"], r"dropout burst must be START,DURATION"),
    (["--torque-scale", "0"], r"torque scale must be in \(0, 10\]"),
    (["--control-hz", "-5"], r"control rate must be in \(0, 20000\] Hz"),
])
def test_bad_realism_flags_are_one_line_errors(flag, match, tmp_path, capsys):
    code = _cli("paper", "--controller", "kinematic", "--duration", "1", "--no-plots", "--quiet",
                *flag, "--out", str(tmp_path / "o"))
    assert code == 2
    assert __import__("re").search(match, capsys.readouterr().err)


def test_run_with_drives_too_weak_for_the_default_start_starts_where_they_hold(tmp_path, capsys):
    import json

    out = tmp_path / "o"
    code = _cli("run", "--robot", "xarm7", "--torque-scale", "0.3", "--controller",
                "inverse-jacobian", "--duration", "1", "--no-plots", "--out", str(out))
    assert code == 0
    assert "starting from a pose the drives can hold" in capsys.readouterr().out
    s = json.loads((out / "inverse-jacobian" / "summary.json").read_text())
    assert s["status"].startswith(("ok", "degraded")) and s["peak_command_over_limit"] < 10


def test_torque_scale_scales_the_effort_limits_and_refuses_arms_without():
    from visadapt.experiments.realism import scale_torque_limits

    sc = scale_torque_limits(_scenario(1.0), 0.3)  # the paper applies none: the URDF's 2000
    assert np.allclose(sc.torque_limits, 600.0)
    with pytest.raises(InputError, match="no finite effort limits"):
        scale_torque_limits(sc.with_(torque_limits=np.full(3, np.inf)), 0.3)


def test_scenario_file_sensing_section(tmp_path):
    from visadapt.errors import ScenarioError
    from visadapt.experiments.scenarios.config import load_scenario_file

    f = tmp_path / "s.toml"
    f.write_text('[robot]\nname = "panda"\n[run]\ncontrol_hz = 500\ntorque_scale = 0.5\n'
                 '[sensing]\ncamera_hz = 15\ndropout = 0.1\ndropout_burst = [5.0, 0.5]\n')
    sc, opts = load_scenario_file(str(f))
    assert sc.control_period == pytest.approx(0.002)
    assert opts["sensing"]["camera_hz"] == 15 and opts["run_extra"] == {"torque_scale": 0.5}
    f.write_text('[robot]\nname = "panda"\n[sensing]\ndropout = 3\n')
    with pytest.raises(ScenarioError, match=r"sensing.*dropout must be a fraction"):
        load_scenario_file(str(f))
    f.write_text('[robot]\nname = "panda"\n[sensing]\ncamera_hzz = 3\n')
    with pytest.raises(ScenarioError, match=r"camera_hzz.*unknown key"):
        load_scenario_file(str(f))


# -- robust mode's latency compensation and image observer ------------------------------------

def _arm(duration):
    from visadapt.experiments.scenarios.generic import arm_scenario
    from visadapt.model.robot import load_robot

    return arm_scenario(load_robot("paper_3dof"), duration=duration)


def test_latency_compensation_is_inactive_with_the_ideal_camera():
    from dataclasses import replace

    sc = _arm(1.0)
    a = run(sc, "inverse-jacobian")
    b = run(sc.with_(loop=replace(sc.loop, predict_image=False, observer_tau=0.0)),
            "inverse-jacobian")
    assert np.array_equal(a.tau, b.tau) and np.array_equal(a.x, b.x)


def test_latency_compensation_keeps_a_slow_late_camera_converging():
    from dataclasses import replace

    sc = _arm(20.0)
    sm = SensorModel(frame_period=1 / 15, latency_frames=2, noise_px=1.0, velocity="difference")
    on = run(sc, "kinematic", sensors=sm).summary()
    off = run(sc.with_(loop=replace(sc.loop, predict_image=False)), "kinematic",
              sensors=sm).summary()
    assert on["status"] == "ok", on["status"]
    assert on["rms_error_last_5s_px"] < 3.0  # the envelope's success: < max(1, 3 sigma)
    assert on["rms_error_last_5s_px"] < 0.7 * off["rms_error_last_5s_px"]


def _biased_observer(bias_on):
    """A 30 Hz camera on a point moving at 40 px/s whose model velocity says 30 px/s: the
    observer's error after 3 s, and the prediction."""
    from types import SimpleNamespace

    from visadapt.runtime.prediction import Prediction

    J = np.array([[30.0, 0.0], [0.0, -12.0]])
    pred = Prediction(1e-3, 4000, compensate=True, tau=0.05, bias=bias_on)
    obs, step = pred.initial(), SimpleNamespace(z_hat=np.array([1.0]), J_hat=J)
    dq, v_true = np.array([1.0, 1.0]), np.array([40.0, -20.0])
    for k in range(3000):  # (the latest frame held between frames, as the loops hand it)
        if k % 33 == 0:
            frame, k_c = v_true * k * 1e-3, k
        x, _, obs = pred.at(obs, step, k, dq, frame, np.zeros(2), k_c)
    return x - v_true * 2999e-3, obs


def test_the_observer_learns_the_model_velocity_error_and_stops_lagging():
    lag, off = _biased_observer(False)
    err, on = _biased_observer(True)
    assert off.bias is None and np.abs(lag).max() > 0.2  # ~ (10 px/s) x tau, less a frame's hold
    assert np.allclose(on.bias, [10.0, -8.0], rtol=5e-3)  # true minus model [px/s], 6 BIAS_TAU
    assert np.abs(err).max() < 0.05 * np.abs(lag).max()


def test_bad_observer_time_constant_is_named():
    from visadapt.errors import InvalidGain
    from visadapt.runtime.options import LoopOptions

    with pytest.raises(InvalidGain, match="observer_tau"):
        LoopOptions.robust(observer_tau=-1.0)
    with pytest.raises(InvalidGain, match="predict_image"):
        LoopOptions(predict_image=1)
    with pytest.raises(InvalidGain, match="governor"):
        LoopOptions.robust(governor=1.0)


def test_torque_stop_aborts_runaway_commands_only_above_the_factor():
    from visadapt.runtime.guard import Abort, Guard

    g = Guard(50.0, 1e4, 0.0)
    g.stop_torque(np.array([2.0, np.inf]), 10.0)
    g.output(np.array([19.9, 1e9]), np.zeros(1), np.zeros(2), np.zeros(2))  # below: goes on
    with pytest.raises(Abort, match=r"commanded torque 20\.1 N m at joint 0 above 10 x its "
                                    r"limit 2 N m"):
        g.output(np.array([20.1, 0.0]), np.zeros(1), np.zeros(2), np.zeros(2))
    assert g.refused_over_limit == pytest.approx(10.05)


def test_the_command_the_torque_stop_refuses_never_reaches_the_plant_and_is_reported_apart():
    sc = _scenario(2.0).with_(mode="robust", torque_limits=np.full(3, 4.0))  # aborts at t = 35 ms
    res = run(sc, "inverse-jacobian")
    s = res.summary()
    assert res.status.startswith("aborted: commanded torque")
    refused = np.abs(res.tau[-1]) / 4.0
    assert s["refused_command_over_limit"] == pytest.approx(refused.max()) and refused.max() > 10
    assert np.isnan(res.tau_applied[-1]).all()  # recorded, not applied
    applied = np.abs(res.tau[:-1]) / 4.0
    assert s["peak_command_over_limit"] == pytest.approx(applied.max()) and applied.max() <= 10


def test_paper_mode_has_no_torque_stop():
    sc = _scenario(0.5).with_(torque_limits=np.full(3, 1e-3))
    res = run(sc, "inverse-jacobian")
    assert res.status == "ok" and res.summary()["peak_command_over_limit"] > 10
