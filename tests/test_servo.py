"""The servo loop (visadapt.servo): the user's own control loop around the adaptive laws."""

from __future__ import annotations

import functools
import json
from dataclasses import replace

import numpy as np
import pytest

from visadapt import load_robot
from visadapt.errors import Diverged, InputError, JointNotFound, NotStarted, ShapeError
from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.runtime.frames import CameraFrames
from visadapt.runtime.trajectories import Circle
from visadapt.servo import FrameTracker, JointMap, ServoLoop, run_servo
from visadapt.sim import SensorModel, load, make_plant


@functools.cache
def panda():
    robot = load_robot("panda", features=[[0.0, 0.0, 0.1]])
    return robot, arm_scenario(robot, duration=20.0)


def nominal_loop(kind, q0, camera_true, **kw):
    """A loop from the NOMINAL camera (the scenario's wrong guess) and a circle around x(q0)."""
    robot, sc = panda()
    x0 = camera_true.project(robot.feature_positions(q0)).ravel()
    target = Circle(x0.reshape(-1, 2), 40.0, 6.0)  # starts 40 px from x0
    return ServoLoop(robot, sc.camera_estimated, kind, target=target, **kw)


@pytest.mark.parametrize("kind", ["inverse-jacobian", "kinematic"])
def test_servo_loop_around_the_pinocchio_plant_is_the_simulator(kind):
    robot, sc = panda()
    sc = sc.with_(duration=4.0)
    ref = run(sc, kind)
    servo = ServoLoop.from_scenario(sc, kind)
    res = run_servo(servo, make_plant(robot, servo.command_kind), sc.camera, sc.duration, sc.q0)
    assert res.status == ref.status == "ok"
    assert res.t.shape == ref.t.shape
    assert np.abs(res.x - ref.x).max() < 1e-9
    assert np.abs(res.q - ref.q).max() < 1e-9
    assert np.abs(res.estimates - ref.estimates).max() < 1e-9 * max(1.0, np.abs(ref.estimates).max())


def test_servo_loop_with_a_slow_late_noisy_camera_is_the_simulator_with_sensor_realism():
    """The simulator's camera realism (frame rate, latency, noise, filtered difference
    velocity) is the servo loop fed timestamped frames: the same numbers."""
    robot, sc = panda()
    # robust mode: the latency compensation and the image observer (issue 12) on in both
    assert sc.loop.predict_image and sc.loop.observer_tau > 0
    sc = sc.with_(duration=3.0)
    sensors = SensorModel(noise_px=0.3, frame_period=0.04, latency_frames=1,
                          velocity="difference", velocity_filter=0.01)
    ref = run(sc, "inverse-jacobian", sensors=sensors)
    servo = ServoLoop.from_scenario(sc, "inverse-jacobian", velocity_filter=0.01)
    res = run_servo(servo, make_plant(robot, "torque"), sc.camera, sc.duration, sc.q0,
                    sensor=CameraFrames(25.0, latency_frames=1, noise_px=0.3))
    assert res.status == ref.status == "ok"
    assert np.abs(res.x_meas - ref.x_meas).max() < 1e-9
    assert np.abs(res.dx_meas - ref.dx_meas).max() < 1e-9
    assert np.abs(res.x - ref.x).max() < 1e-9
    assert servo.counters()["frames"] == 75  # the start frame and the 74 delivered by 3 s
    # the measures act: without them the simulator's run is another one
    off = run(sc.with_(loop=replace(sc.loop, predict_image=False, observer_tau=0.0)),
              "inverse-jacobian", sensors=sensors)
    assert np.abs(off.x - ref.x).max() > 1e-3


def test_robust_mode_moves_late_frames_forward_and_observes_a_slow_camera():
    robot, sc = panda()
    x0 = sc.camera.project(robot.feature_positions(sc.q0)).ravel()
    dq = np.full(robot.nv, 0.05)
    fast = nominal_loop("kinematic", sc.q0, sc.camera)
    fast.start(sc.q0, x0, t=0.0)
    for k in range(1, 5):  # a frame at every tick, captured now: stepped on as it is
        out = fast.update(k * 1e-3, sc.q0, dq, x0 + 0.01 * k)
        assert np.array_equal(out.x, x0 + 0.01 * k) and out.measurement == "new"
    for k in range(5, 8):  # no frame: the latest moved on by the estimated image motion
        held = fast.update(k * 1e-3, sc.q0, dq, None)
        assert held.measurement == "predicted"
    assert np.linalg.norm(held.dx) > 1.0  # the model image velocity [px/s], not the filter's
    assert np.allclose(held.x - (x0 + 0.04), 3e-3 * held.dx, rtol=0.05)
    # a frame that arrives three ticks after its capture: moved forward by the motion since
    out = fast.update(8e-3, sc.q0, dq, x0 + 0.05, x_time=5e-3)
    assert out.measurement == "new"
    assert np.allclose(out.x - (x0 + 0.05), 3e-3 * out.dx, rtol=0.05)
    # a 30 Hz camera: the observer blends a new frame in, L = 1 - exp(-33 ms / 50 ms)
    slow = nominal_loop("kinematic", sc.q0, sc.camera)
    slow.start(sc.q0, x0, t=0.0)
    for k in range(1, 33):
        before = slow.update(k * 1e-3, sc.q0, dq * 0.0, None)
    new = slow.update(33e-3, sc.q0, dq * 0.0, x0 + 1.0)
    gain = 1.0 - np.exp(-33e-3 / sc.loop.observer_tau)
    assert np.allclose(new.x - before.x, gain * (x0 + 1.0 - before.x), atol=1e-9)


def _run_nominal(kind, t0, q0, duration=20.0, sensor=None, **kw):
    robot, sc = panda()
    servo = nominal_loop(kind, q0, sc.camera, **kw)
    res = run_servo(servo, make_plant(robot, servo.command_kind), sc.camera, duration, q0, t0=t0,
                    sensor=sensor)
    return servo, res


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["inverse-jacobian", "transpose-jacobian", "kinematic"])
def test_start_at_any_time_and_configuration_converges_the_same(kind):
    robot, sc = panda()
    _, ref = _run_nominal(kind, 0.0, sc.q0)
    _, late = _run_nominal(kind, 12345.678, sc.q0, duration=6.0)  # (the same run: its start)
    rms = ref.summary()["rms_error_last_5s_px"]
    assert ref.status == late.status == "ok" and rms < 1.0
    n = late.x.shape[0]
    assert n == 6001 and np.abs(late.x - ref.x[:n]).max() < 1e-6  # only the clock's rounding
    assert late.metadata["start_time_s"] == 12345.678 and late.t[0] == 0.0
    rng = np.random.default_rng(7)
    q_any = robot.configuration(robot.angles(sc.q0) + 0.15 * rng.standard_normal(robot.nv))
    _, other = _run_nominal(kind, 3.5, q_any)
    assert other.status == "ok" and other.summary()["rms_error_last_5s_px"] < 1.0


@pytest.mark.slow
def test_slow_asynchronous_camera_with_latency_and_lost_frames_converges():
    _, sc = panda()
    cam = CameraFrames(rate=30.0, latency_frames=1, drop=0.1, phase=0.0123, seed=1)
    servo, res = _run_nominal("kinematic", 0.0, sc.q0, sensor=cam, between_frames="predict")
    c = servo.counters()
    assert res.status == "ok", res.status
    assert 0.05 * 600 < c["missed_frames"] < 0.2 * 600 and c["frames"] > 500
    assert res.summary()["rms_error_last_5s_px"] < 1.5


def test_missing_measurement_holds_and_pauses_adaptation():
    robot, sc = panda()
    servo = nominal_loop("kinematic", sc.q0, sc.camera, control_period=0.001)
    x0 = sc.camera.project(robot.feature_positions(sc.q0)).ravel()
    dq = np.zeros(robot.nv)
    servo.start(sc.q0, x0, t=10.0)
    servo.update(10.0, sc.q0, dq, None)
    out = servo.update(10.001, sc.q0, dq, x0 + 1.0)
    assert out.measurement == "new" and out.adapting
    est = servo.estimates
    lost = servo.update(10.002, sc.q0, dq, np.full_like(x0, np.nan))
    assert not lost.adapting and np.array_equal(lost.x, x0 + 1.0)  # held
    assert servo.counters()["missed_frames"] == 1
    after = servo.update(10.003, sc.q0, dq, None)
    assert not after.adapting  # still paused: no good frame since the lost one
    assert not np.array_equal(servo.estimates, est)  # the step before the loss integrated
    est = servo.estimates
    servo.update(10.004, sc.q0, dq, None)
    assert np.array_equal(servo.estimates, est)  # paused steps integrate nothing
    good = servo.update(10.005, sc.q0, dq, x0 + 0.5)
    assert good.adapting and good.measurement == "new"
    stale = servo.update(10.5, sc.q0, dq, None)
    assert stale.measurement == "stale" and not stale.adapting
    assert servo.counters()["stale_steps"] == 1


def test_frame_tracker_velocity_filter_and_prediction():
    f = FrameTracker(2, velocity_filter=0.0, between_frames="predict")
    f.frame([0.0, 0.0], 0.0)
    f.frame([1.0, 2.0], 0.1)
    x, dx, fresh = f.at(0.15)
    assert np.allclose(dx, [10.0, 20.0]) and np.allclose(x, [1.5, 3.0]) and fresh
    assert not f.frame([5.0, 5.0], 0.1)  # the same capture time again: not a new frame
    g = FrameTracker(2, velocity_filter=0.05)
    g.frame([0.0, 0.0], 0.0)
    g.frame([1.0, 0.0], 0.1)
    assert np.isclose(g.dx[0], 10.0 * (1 - np.exp(-2.0)))
    with pytest.raises(ShapeError):
        g.frame([1.0, 2.0, 3.0], 0.2)
    with pytest.raises(InputError, match="hold"):
        FrameTracker(2, between_frames="extrapolate")


def test_commands_are_clipped_to_the_limits_and_flagged(tmp_path):
    robot, sc = panda()
    servo = nominal_loop("inverse-jacobian", sc.q0, sc.camera, limits=0.5)
    x0 = sc.camera.project(robot.feature_positions(sc.q0)).ravel()
    servo.start(sc.q0, x0)
    out = servo.update(0.0, sc.q0, np.zeros(robot.nv), None)
    assert out.saturated and np.all(np.abs(out.command) <= 0.5)
    assert np.all(np.abs(out.step.command[out.clipped]) > 0.5)  # gravity needs more than 0.5 N m
    servo.update(0.001, sc.q0, np.zeros(robot.nv), x0)
    folder = servo.save(str(tmp_path / "run"))
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["torque_saturation_events"] == 2
    assert summary["status"] == "degraded: 2 torque-saturation steps"  # flagged, never hidden
    back = load(folder)
    assert back.t.shape == (2,) and back.metadata["clipped_updates"] == 2
    urdf = nominal_loop("inverse-jacobian", sc.q0, sc.camera)
    assert np.allclose(urdf.limits, robot.model.effortLimit)
    vel = nominal_loop("kinematic", sc.q0, sc.camera)
    assert np.allclose(vel.limits, robot.model.velocityLimit)


def test_driver_joint_names_with_continuous_joints_and_extras():
    kinova = load_robot("kinova")
    assert kinova.nq != kinova.nv
    names = ["gripper", *reversed(kinova.joint_names)]
    jm = JointMap(kinova, names)
    rng = np.random.default_rng(0)
    q = kinova.random_configuration(rng)
    pos = jm.from_configuration(q)
    assert pos[0] == 0.0 and np.allclose(jm.configuration(pos), q)
    assert np.allclose(jm.velocity(np.arange(len(names), dtype=float)),
                       np.arange(len(names))[1:][::-1])
    cmd = np.arange(kinova.nv, dtype=float)
    assert np.allclose(jm.to_driver(cmd), [0.0, *cmd[::-1]])
    with pytest.raises(JointNotFound, match=kinova.joint_names[0]):
        JointMap(kinova, names[2:])
    with pytest.raises(ShapeError, match="driver positions"):
        jm.configuration(pos[1:])
    with pytest.raises(InputError, match="duplicate"):
        JointMap(kinova, [*names, names[1]])


def test_driver_joint_names_without_continuous_joints_or_extras_map_by_one_gather():
    panda = load_robot("panda")
    names = list(reversed(panda.joint_names))  # (the driver's order: the model's, reversed)
    jm = JointMap(panda, names)
    pos = np.arange(panda.nv, dtype=float) / 10
    q = jm.configuration(pos)
    assert np.array_equal(q, pos[::-1]) and q is not pos
    pos_list = jm.configuration(list(pos))  # (a list, or integers, is converted)
    assert np.array_equal(pos_list, q) and np.array_equal(jm.configuration(range(panda.nv)),
                                                          np.arange(panda.nv)[::-1])
    assert np.array_equal(jm.from_configuration(q), pos)
    cmd = np.arange(panda.nv, dtype=float)
    out = jm.to_driver(cmd)
    assert np.array_equal(out, cmd[::-1])
    out[0] = -1.0  # (a new array: the caller's command is untouched)
    assert cmd[-1] == panda.nv - 1
    with pytest.raises(ShapeError, match="driver positions"):
        jm.configuration(pos[1:])
    with pytest.raises(ShapeError, match="command"):
        jm.to_driver(cmd[1:])


def test_a_target_outside_the_image_is_refused_at_construction_without_a_driver():
    from visadapt.errors import TrajectoryOutsideImage

    robot, sc = panda()
    cam = sc.camera
    assert cam.width and cam.height  # (a bounded image: there is an outside)
    x0 = cam.project(robot.feature_positions(sc.q0)).ravel()
    for target in (x0 + [cam.width, 0.0], lambda t: (x0 + [0.0, -x0[1] - 5.0], 0 * x0, 0 * x0)):
        with pytest.raises(TrajectoryOutsideImage) as err:
            ServoLoop(robot, cam, "kinematic", target=target)
        msg = str(err.value)
        assert "\n" not in msg and "leaves the image at t = 0.000 s" in msg
        assert f"0 <= u <= {cam.width}" in msg
    ServoLoop(robot, cam, "kinematic", target=x0 + [10.0, 0.0])  # inside: accepted


def test_servo_errors_name_the_problem():
    robot, sc = panda()
    servo = nominal_loop("kinematic", sc.q0, sc.camera)
    x0 = sc.camera.project(robot.feature_positions(sc.q0)).ravel()
    dq = np.zeros(robot.nv)
    with pytest.raises(NotStarted):
        servo.update(0.0, sc.q0, dq, x0)
    with pytest.raises(ShapeError, match="measured image"):
        servo.start(sc.q0, x0[:1])
    with pytest.raises(InputError, match="measured image"):
        servo.start(sc.q0, np.full_like(x0, np.nan))
    servo.start(sc.q0, x0, t=1.0)
    servo.update(1.0, sc.q0, dq)
    with pytest.raises(InputError, match="must increase"):
        servo.update(1.0, sc.q0, dq)
    with pytest.raises(ShapeError, match="dq"):
        servo.update(1.1, sc.q0, dq[:3])
    with pytest.raises(InputError, match="unknown controller"):
        ServoLoop(robot, sc.camera, "pid", target=x0)
    with pytest.raises(ShapeError, match="set-point"):
        ServoLoop(robot, sc.camera, "kinematic", target=[1.0, 2.0, 3.0, 4.0])
    loop = ServoLoop(robot, sc.camera, "kinematic", target=lambda t: x0 + [np.sin(t), 0.0])
    loop.start(sc.q0, x0)
    assert np.allclose(loop.target(0.0)[0], x0)  # robust mode: the blend starts at x0
    with pytest.raises(ShapeError, match="target trajectory"):
        ServoLoop(robot, sc.camera, "kinematic", target=lambda t: np.zeros(4))
    with pytest.raises(Diverged, match="image error"):
        bad = nominal_loop("kinematic", sc.q0, sc.camera, diverged=(50.0, 5.0))
        bad.start(sc.q0, x0)
        bad.update(0.001, sc.q0, dq, x0 + 100.0)
    assert bad.status.startswith("aborted: image error")
