"""The fake driver and tracker: the interfaces a user implements for their arm."""

from __future__ import annotations

import numpy as np
import pytest

from visadapt import PinholeCamera, load_robot
from visadapt.errors import InputError
from visadapt.experiments.fake import FakeDriver, FakeTracker
from visadapt.servo import ServoLoop


def test_velocity_driver_loop_with_lost_frames_converges_and_logs(tmp_path):
    robot = load_robot("ur5", features=[[0.0, 0.0, 0.1]])
    q0 = robot.configuration([0.0, -1.2, 1.6, -1.9, -1.57, 0.0])
    cam = PinholeCamera.look_at(eye=[1.2, 0.9, 0.9], target=[0.3, 0.1, 0.3], fx=800,
                                width=640, height=480)
    nominal = PinholeCamera.look_at(eye=[1.25, 0.86, 0.93], target=[0.3, 0.1, 0.3], fx=740,
                                    width=640, height=480)
    driver = FakeDriver(robot, "velocity", rate=500.0, q0=q0)
    assert driver.joint_names == list(reversed(robot.joint_names))
    tracker = FakeTracker(driver, cam, rate=60.0, latency_frames=2, noise_px=0.2, drop=0.1)
    t, pos, vel = driver.read()
    x, t_cap = tracker.wait()
    goal = x + np.array([-25.0, 15.0])
    servo = ServoLoop(robot, nominal, "kinematic", target=goal, control_period=driver.period,
                      joint_names=driver.joint_names, between_frames="predict")
    servo.start(pos, x, t=t)
    while t < servo.t0 + 6.0:
        t, pos, vel = driver.read()
        x, t_cap = tracker.poll()
        out = servo.update(t, pos, vel, x, x_time=t_cap)
        driver.send(out.driver_command)
    x_true = cam.project(robot.feature_positions(driver.true_configuration)).ravel()
    assert np.linalg.norm(x_true - goal) < 1.0
    c = servo.counters()
    assert c["missed_frames"] > 10 and c["updates"] == driver.sent
    res = servo.result()
    assert res.metadata["truth"] is False and np.array_equal(res.x, res.x_meas)
    assert np.isnan(res.z).all()  # a real loop knows no depth
    servo.save(str(tmp_path / "log"))
    assert (tmp_path / "log" / "summary.json").exists()


def test_driver_checks_the_command_size():
    robot = load_robot("panda")
    driver = FakeDriver(robot, "torque")
    assert len(driver.joint_names) == 9  # 7 arm joints and the 2 locked fingers
    with pytest.raises(InputError, match="one per driver joint"):
        driver.send(np.zeros(7))
    with pytest.raises(InputError, match="kind"):
        FakeDriver(robot, "torque", plant=__import__("visadapt.sim", fromlist=["x"])
                   .make_plant(robot, "velocity"))
