"""The servo loop's diagnostics tell the truth: the task error, one status, what was judged,
capture times (issue 19, item 5)."""

from __future__ import annotations

import functools
import json
import math

import numpy as np
import pytest

from visadapt import PinholeCamera, load_robot
from visadapt.errors import InvalidTiming, NonFiniteInput, VisadaptError
from visadapt.experiments.fake import FakeDriver, FakeTracker
from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.runtime.result import MEASURED_IMAGE, TRUE_IMAGE
from visadapt.servo import FrameTracker, ServoLoop

Q_HOME = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]


@functools.cache
def panda():
    robot = load_robot("panda", features=[[0.0, 0.0, 0.1]])
    cam = PinholeCamera.look_at(eye=[0.9, 1.2, 0.8], target=[0.3, 0.0, 0.45], fx=800,
                                width=640, height=480)
    nominal = PinholeCamera.look_at(eye=[0.94, 1.16, 0.82], target=[0.3, 0.0, 0.45], fx=880,
                                    width=640, height=480)
    return robot, cam, nominal


def rig(kind="kinematic", rate=250.0, noise_px=0.0, offset=(20.0, -10.0), **kw):
    """A fake driver and tracker (60 Hz, no latency), and a loop started on the first frame
    with the set-point ``x(0) + offset``."""
    robot, cam, nominal = panda()
    driver = FakeDriver(robot, "velocity" if kind == "kinematic" else "torque", rate=rate,
                        q0=robot.configuration(Q_HOME))
    tracker = FakeTracker(driver, cam, rate=60.0, latency_frames=0, noise_px=noise_px, seed=3)
    t, pos, _ = driver.read()
    x, _ = tracker.wait()
    servo = ServoLoop(robot, nominal, kind, target=x + np.asarray(offset),
                      control_period=driver.period, joint_names=driver.joint_names, **kw)
    servo.start(pos, x, t=t)
    return driver, tracker, servo


def drive(driver, tracker, servo, seconds, truth=False):
    """Run the loop for ``seconds``; log the tracker's truth after each update if asked."""
    out = None
    for _ in range(int(round(seconds / driver.period))):
        t, pos, vel = driver.read()
        x, t_cap = tracker.poll()
        out = servo.update(t, pos, vel, x, x_time=t_cap)
        if truth:
            servo.log.truth(*tracker.truth())
        driver.send(out.driver_command)
    return out


def test_error_px_is_against_the_task_target_and_the_blend_is_its_own_field():
    far = (300.0, 0.0)  # a far set-point, at u = 616 px in the 640 px image
    driver, tracker, servo = rig(offset=far)
    out = drive(driver, tracker, servo, 0.02)
    # robust mode: the reference starts at x(0) and blends slowly into the target
    assert out.reference_error_px < 1.0
    assert np.allclose(out.x_task, servo.target_spec(0.0)[0])
    assert abs(out.error_px - 300.0) < 2.0  # the arm is ~300 px from what the user asked
    assert out.error_px == pytest.approx(np.linalg.norm(out.x - out.x_task))
    assert out.reference_error_px == pytest.approx(np.linalg.norm(out.x - out.x_d))
    assert servo.result().summary()["task_initial_error_px"] == pytest.approx(300.0, abs=1e-6)
    # paper mode tracks the task itself: the two errors are one
    driver, tracker, paper = rig(mode="paper")
    out = drive(driver, tracker, paper, 0.008)
    assert np.array_equal(out.x_task, out.x_d) and out.error_px == out.reference_error_px
    assert out.error_px > 15.0


def test_status_is_the_saved_summarys(tmp_path):
    robot, _, _ = panda()
    driver, tracker, servo = rig("inverse-jacobian", rate=1000.0, limits=0.5)
    assert servo.status == "not judged: no update yet"
    drive(driver, tracker, servo, 0.003)  # gravity needs more than 0.5 N m: clipped
    assert servo.run_status == "ok"  # the loop's own state: nothing aborted
    assert servo.status == "degraded: 3 torque-saturation steps"
    servo.save(str(tmp_path / "a"))
    saved = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert saved["status"] == servo.status
    drive(driver, tracker, servo, 0.002)  # the judgment follows the log
    assert servo.status == "degraded: 5 torque-saturation steps"
    # without a log there is nothing to judge, and the status says so
    driver, tracker, bare = rig(record=False)
    drive(driver, tracker, bare, 0.008)
    assert bare.status.startswith("not judged: record=False")
    unstarted = ServoLoop(robot, panda()[2], "kinematic", target=np.zeros(2))
    assert unstarted.status == "not started"


def test_aborted_status_is_the_summarys(tmp_path):
    driver, tracker, servo = rig(diverged=(50.0, 5.0), offset=(0.0, 0.0))
    drive(driver, tracker, servo, 0.008)
    t, pos, vel = driver.read()
    with pytest.raises(VisadaptError, match="image error"):
        servo.update(t, pos, vel, tracker.truth()[0] + 100.0)
    assert servo.status.startswith("aborted: image error") and servo.status == servo.run_status
    servo.save(str(tmp_path / "b"))
    assert json.loads((tmp_path / "b" / "summary.json").read_text())["status"] == servo.status


def test_summary_judges_the_true_image_where_there_is_one():
    """A 10 s loop holding a set-point through a 1 px-noise camera: the measured frames' RMS
    is the noise's (sqrt(2) px per point), the true one far lower. Judged on the measured
    image it is 'not converged'; given the truth, the summary judges that and says so."""
    runs = {}
    for truth in (False, True):
        driver, tracker, servo = rig(noise_px=1.0, offset=(0.0, 0.0))
        drive(driver, tracker, servo, 10.2, truth=truth)
        runs[truth] = (servo.result(), servo.result().summary(), servo.status)
    res, blind, status = runs[False]
    assert blind["judged_on"] == MEASURED_IMAGE and res.judged_on == MEASURED_IMAGE
    assert blind["rms_error_last_5s_px"] > 1.2
    assert status == blind["status"]
    assert status.startswith("degraded: not converged (RMS last 5 s of the measured image")
    res, seen, status = runs[True]
    assert seen["judged_on"] == TRUE_IMAGE
    assert seen["rms_error_last_5s_px"] < 0.5 * blind["rms_error_last_5s_px"]
    assert status == seen["status"] == "ok"
    # the same frames: the measured-image judgment is the RMS of the frames
    last5 = res.t >= res.t[-1] - 5.0 - 1e-9
    meas = np.linalg.norm(res.x_meas - res.x_d, axis=1)[last5]
    assert math.sqrt(np.mean(meas**2)) == pytest.approx(blind["rms_error_last_5s_px"])


def test_simulator_summary_says_it_judged_the_true_image():
    robot = load_robot("panda", features=[[0.0, 0.0, 0.1]])
    res = run(arm_scenario(robot, duration=0.05), "kinematic")
    assert res.summary()["judged_on"] == TRUE_IMAGE
    assert res.summary()["out_of_order_frames"] == 0


@pytest.mark.parametrize("x_time", [math.inf, -math.inf, math.nan, "soon", 1.0])
def test_capture_time_in_the_future_or_not_finite_is_a_typed_one_line_error(x_time):
    driver, tracker, servo = rig()
    drive(driver, tracker, servo, 0.02)
    t, pos, vel = driver.read()
    x = tracker.truth()[0]
    bad = t + x_time if x_time == 1.0 else x_time  # 1 s in the future
    before = servo.counters()
    with pytest.raises(InvalidTiming) as err:
        servo.update(t, pos, vel, x, x_time=bad)
    msg = str(err.value)
    assert "\n" not in msg and "x_time" in msg and repr(bad) in msg
    assert "finite and at or before the tick's time" in msg
    assert servo.counters() == before  # nothing taken
    out = servo.update(t, pos, vel, x, x_time=t)  # the loop goes on
    assert out.measurement == "new"
    assert servo.counters()["frames"] == before["frames"] + 1


def test_frame_older_than_the_previous_is_dropped_and_counted(tmp_path):
    driver, tracker, servo = rig(between_frames="predict")
    drive(driver, tracker, servo, 0.02)
    frames = servo.counters()["frames"]
    t, pos, vel = driver.read()
    x = tracker.truth()[0]
    cap = t - 0.002
    out = servo.update(t, pos, vel, x, x_time=cap)
    assert out.measurement == "new"
    driver.send(out.driver_command)
    t, pos, vel = driver.read()
    out = servo.update(t, pos, vel, x + 5.0, x_time=cap - 0.001)  # before the previous one
    assert out.measurement != "new" and not np.allclose(out.x, x + 5.0)
    c = servo.counters()
    assert c["out_of_order_frames"] == 1 and c["frames"] == frames + 1
    driver.send(out.driver_command)
    out = drive(driver, tracker, servo, 0.02)  # later frames are taken again
    assert servo.counters()["frames"] > frames + 1
    servo.save(str(tmp_path / "c"))
    summary = json.loads((tmp_path / "c" / "summary.json").read_text())
    # (the tracker's next frame may be older than the injected one: counted as well)
    n = servo.counters()["out_of_order_frames"]
    assert summary["out_of_order_frames"] == n >= 1
    assert servo.result().metadata["out_of_order_frames"] == n


def test_frame_tracker_counts_out_of_order_and_refuses_non_finite_times():
    f = FrameTracker(2)
    assert f.frame([0.0, 0.0], 1.0)
    assert not f.frame([1.0, 1.0], 1.0) and f.out_of_order == 0  # the same frame again
    assert not f.frame([1.0, 1.0], 0.5) and f.out_of_order == 1
    for bad in (math.inf, math.nan):
        with pytest.raises(InvalidTiming, match="finite"):
            f.frame([1.0, 1.0], bad)
    assert f.frame([1.0, 1.0], 1.1) and f.frames == 2


def test_update_time_must_be_finite():
    driver, tracker, servo = rig()
    _, pos, vel = driver.read()
    for bad in (math.inf, math.nan, -math.inf):
        with pytest.raises(NonFiniteInput, match="'t'"):
            servo.update(bad, pos, vel)
