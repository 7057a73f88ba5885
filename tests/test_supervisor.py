"""The safety supervisor: limits, the latched stop, frame gating, torque-rate smoothing and
the set-ups it refuses."""

from __future__ import annotations

import numpy as np
import pytest

from visadapt import PinholeCamera, load_robot
from visadapt.drivers import UnsupportedCommand
from visadapt.errors import InputError, TrajectoryOutsideImage
from visadapt.experiments.fake import FakeDriver
from visadapt.servo.supervisor import Limits, Supervisor, diverged_thresholds, refuse_setup

Q0 = np.array([0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785])


@pytest.fixture(scope="module")
def fr3():
    return load_robot("fr3")


class _Franka:
    torque_rate = 1000.0


def test_limits_come_from_the_urdf_and_the_driver(fr3):
    lim = Limits.from_model(fr3.model, _Franka())
    assert np.allclose(lim.velocity, [2.62] * 4 + [5.26, 4.18, 5.26])
    assert np.allclose(lim.effort, [87] * 4 + [12] * 3)
    assert lim.torque_rate == 1000.0 and np.isclose(lim.upper[3], -0.1169)
    speed, err = diverged_thresholds(lim, 640, 480, 4)
    assert speed == pytest.approx(1.5 * np.linalg.norm(lim.velocity))
    assert err == pytest.approx(800.0 * 2)
    assert Limits.from_model(fr3.model).torque_rate == np.inf


def test_a_stop_is_latched_until_reset(fr3):
    sup = Supervisor(Limits.from_model(fr3.model), "velocity")
    st = sup.start(0.0, Q0)
    q = Q0.copy()
    q[3] = -0.1169 - 0.01  # past joint 4's upper limit
    st = sup.check(st, 0.001, q, np.zeros(7))
    assert st.stopped and "joint 3" in st.stopped
    # the arm is back inside and slow: still stopped, every command is the safe one
    for k in range(20):
        st = sup.check(st, 0.002 + k * 1e-3, Q0, np.zeros(7))
        sent, limited, st = sup.command(st, 0.002 + k * 1e-3, Q0, np.zeros(7), np.ones(7))
        assert not sent.any() and limited
    st = sup.reset(st, 0.05, Q0)
    assert st.stopped is None
    sent, limited, st = sup.command(st, 0.051, Q0, np.zeros(7), np.full(7, 0.1))
    assert np.allclose(sent, 0.1) and not limited


def test_braking_distance_and_speed_stop_the_arm(fr3):
    sup = Supervisor(Limits.from_model(fr3.model, margin=0.05, brake=5.0), "torque")
    st = sup.start(0.0, Q0)
    q = Q0.copy()
    q[0] = 2.9007 - 0.3  # 0.3 rad from the limit: brakes within 0.25 rad below 1.58 rad/s
    dq = np.zeros(7)
    dq[0] = 1.5
    assert sup.check(st, 0.0, q, dq).stopped is None
    dq[0] = 1.7
    assert "would brake" in sup.check(st, 0.0, q, dq).stopped
    dq = np.zeros(7)
    dq[5] = 4.18 * 1.2
    stopped = sup.check(st, 0.0, Q0, dq)
    assert "velocity limit" in stopped.stopped
    tau, _, _ = sup.command(stopped, 0.001, Q0, dq, np.ones(7))
    assert tau[5] < 0 and np.allclose(tau[:5], 0)  # damping against the motion, rate-limited


def test_safe_torque_holds_gravity_when_the_robot_does_not():
    robot = load_robot("paper_3dof")
    g = np.array([0.0, 3.0, 1.0])
    sup = Supervisor(Limits.from_model(robot.model), "torque", gravity=lambda q: g)
    assert np.allclose(sup.safe(np.zeros(3), np.zeros(3)), g)


def test_a_torque_step_is_spread_at_the_rate_limit(fr3):
    sup = Supervisor(Limits.from_model(fr3.model, _Franka()), "torque")
    st = sup.start(0.0, Q0)
    step = np.zeros(7)
    step[0] = 6.3
    sent_all = []
    for k in range(1, 10):
        sent, limited, st = sup.command(st, k * 1e-3, Q0, np.zeros(7), step)
        sent_all.append(sent[0])
    rates = np.diff([0.0, *sent_all]) / 1e-3
    assert rates.max() <= 1000.0 + 1e-9 and sent_all[-1] == pytest.approx(6.3)
    assert sent_all[0] == pytest.approx(1.0) and st.limited == 6
    big = np.full(7, 500.0)
    sent, _, _ = sup.command(st, 10.0, Q0, np.zeros(7), big)  # a long gap: clipped to effort
    assert np.allclose(sent, [87] * 4 + [12] * 3)


def test_velocity_commands_slow_down_toward_a_limit(fr3):
    sup = Supervisor(Limits.from_model(fr3.model, margin=0.05, brake=5.0), "velocity")
    st = sup.start(0.0, Q0)
    q = Q0.copy()
    q[0] = 2.9007 - 0.05 - 0.004  # 4 mm of room: at most sqrt(2 * 5 * 0.004) = 0.2 rad/s
    v = np.zeros(7)
    v[0] = 1.0
    sent, limited, _ = sup.command(st, 0.001, q, np.zeros(7), v)
    assert sent[0] == pytest.approx(0.2) and limited
    v[0] = -1.0
    sent, limited, _ = sup.command(st, 0.001, q, np.zeros(7), v)
    assert sent[0] == -1.0 and not limited


def test_outliers_are_dropped_counted_and_a_run_of_them_stops(fr3):
    sup = Supervisor(Limits.from_model(fr3.model), "velocity", gate_px=40.0, outlier_run=3)
    st = sup.start(0.0, Q0)
    pred = np.array([320.0, 240.0, 330.0, 250.0])
    ok, st = sup.frame(st, 0.03, pred + 2.0, pred)
    assert ok and st.t_frame == 0.03
    ok, st = sup.frame(st, 0.06, pred + np.array([200.0, 0, 0, 0]), pred)
    assert not ok and st.outliers == 1 and st.stopped is None and st.t_frame == 0.03
    ok, st = sup.frame(st, 0.09, pred, pred)
    assert ok and st.run == 0
    for k in range(3):
        ok, st = sup.frame(st, 0.12 + 0.03 * k, pred + 100.0, pred)
    assert st.outliers == 4 and "3 frames in a row" in st.stopped
    ok, st2 = sup.frame(st, 0.3, np.full(4, np.nan), pred)
    assert not ok and st2.outliers == 4  # a lost marker is not an outlier


def test_the_tracker_lost_and_the_stalled_loop_watchdogs(fr3):
    sup = Supervisor(Limits.from_model(fr3.model), "velocity", lost_after=0.5)
    st = sup.start(0.0, Q0)
    _, st = sup.frame(st, 0.2, np.ones(2), None)
    for t in np.arange(0.01, 0.695, 0.01):  # ticks every 10 ms, no frame after 0.2 s
        st = sup.check(st, t, Q0, np.zeros(7))
        _, _, st = sup.command(st, t, Q0, np.zeros(7), np.zeros(7))
    assert st.stopped is None
    assert "tracker lost" in sup.check(st, 0.71, Q0, np.zeros(7)).stopped
    # an update 0.6 s after the previous one: the user's loop stalled
    assert "control loop stalled" in sup.check(st, 0.69 + 0.6, Q0, np.zeros(7)).stopped


def test_impossible_setups_are_refused(fr3):
    cam = PinholeCamera.look_at(eye=[1.2, 0.0, 0.8], target=[0.3, 0.0, 0.4], fx=800,
                                width=640, height=480)
    p = fr3.feature_positions(Q0)
    refuse_setup(cam, target_points=[320, 240], marker_points=p, law_kind="torque",
                 driver=_Kind("torque"))
    with pytest.raises(TrajectoryOutsideImage):
        refuse_setup(cam, target_points=[700, 240])
    behind = PinholeCamera.look_at(eye=[-1.2, 0.0, 0.8], target=[-2.0, 0.0, 0.4], fx=800)
    with pytest.raises(InputError, match="behind it"):
        refuse_setup(behind, marker_points=p)
    narrow = PinholeCamera.look_at(eye=[1.2, 0.0, 0.8], target=[0.3, 1.5, 0.4], fx=800)
    with pytest.raises(InputError, match="outside the 640 x 480 image"):
        refuse_setup(narrow, marker_points=p)
    with pytest.raises(UnsupportedCommand, match="takes joint velocity"):
        refuse_setup(cam, law_kind="torque", driver=FakeDriver(load_robot("paper_3dof"),
                                                               "velocity"))
    sup = Supervisor(Limits.from_model(fr3.model), "velocity")
    with pytest.raises(InputError, match="within 0.05 rad of its limits"):
        sup.start(0.0, np.r_[Q0[:3], -0.13, Q0[4:]])
    with pytest.raises(InputError, match="valid are"):
        Supervisor(Limits.from_model(fr3.model), "position")


class _Kind:
    def __init__(self, kind):
        self.command_kind = kind
