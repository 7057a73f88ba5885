"""The Driver protocol, the fake arm behind it, the built-in FR3 and the franky driver
against franky-sim (libfranka's protocol on MuJoCo's FR3, over loopback)."""

from __future__ import annotations

import os
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from visadapt import load_robot
from visadapt.drivers import Driver, DriverBase, DriverClosed, RobotFault, check_driver
from visadapt.errors import InputError, ShapeError
from visadapt.experiments.fake import FakeDriver


def test_fake_driver_is_a_driver_and_stops_on_an_exception():
    robot = load_robot("paper_3dof")
    driver = FakeDriver(robot, "velocity")
    check_driver(driver)
    assert isinstance(driver, Driver)
    assert driver.command_kind == "velocity" and driver.compensates_gravity is False
    with pytest.raises(RuntimeError, match="user code failed"), driver:
        driver.read()
        raise RuntimeError("user code failed")
    assert driver.stopped
    with pytest.raises(DriverClosed):
        driver.read()
    with pytest.raises(DriverClosed):
        driver.send(np.zeros(len(driver.joint_names)))
    driver.stop()  # idempotent


class _Half(DriverBase):
    joint_names, period, command_kind = ["a", "b"], 0.001, "current"

    def read(self):
        return 0.0, np.zeros(2), np.zeros(2)


@pytest.mark.parametrize("change, match", [
    ({}, "lacks send, stop, compensates_gravity"),
    ({"send": print, "stop": print, "compensates_gravity": True}, "command_kind 'current'"),
    ({"send": print, "stop": print, "compensates_gravity": True, "command_kind": "torque",
      "period": -1.0}, "period -1.0"),
    ({"send": print, "stop": print, "compensates_gravity": True, "command_kind": "torque",
      "joint_names": ["a", "a"]}, "distinct names"),
])
def test_check_driver_names_what_is_wrong(change, match):
    d = _Half()
    for k, v in change.items():
        setattr(d, k, v)
    with pytest.raises(InputError, match=match):
        check_driver(d)


def test_builtin_fr3_has_franky_joint_names_and_the_tcp():
    robot = load_robot("fr3")
    assert robot.joint_names == tuple(f"fr3_joint{i}" for i in range(1, 8))
    assert robot.ee_frame == "fr3_hand_tcp"
    lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    assert np.allclose(lo[3], -3.077) and np.allclose(hi[5], 4.6216)
    assert np.allclose(robot.model.effortLimit, [87] * 4 + [12] * 3)


# -- franky against franky-sim ------------------------------------------------------------------

franky_sim = pytest.importorskip("franky_sim")
pytest.importorskip("franky")


@pytest.fixture(scope="module")
def sim():
    from visadapt.experiments.bench.realtime import franky_sim_server

    robot, server = franky_sim_server()
    yield robot
    server.cleanup()


def _realtime_threads() -> list[int]:
    """Threads of this process under a real-time scheduling policy (Linux)."""
    if not hasattr(os, "sched_getscheduler") or not os.path.isdir("/proc/self/task"):
        return []
    found = []
    for name in os.listdir("/proc/self/task"):
        try:
            if os.sched_getscheduler(int(name)) in (os.SCHED_FIFO, os.SCHED_RR):
                found.append(int(name))
        except OSError:
            continue
    return found


def test_normal_priority_threads_moves_only_the_real_time_threads_back(monkeypatch):
    """Every SCHED_FIFO / SCHED_RR thread of the process is put back to SCHED_OTHER, the others
    are left alone, and a thread that ends (or refuses) meanwhile is passed over. The
    scheduler is replaced by a record of five threads, so the check runs the same whether or
    not this process may raise a priority (on a real motion: the franky torque test below)."""
    import visadapt.drivers.franky as franky_driver

    FIFO, RR, OTHER = 1, 2, 0
    policy = {11: FIFO, 12: OTHER, 13: RR, 14: FIFO, 15: OTHER}
    set_calls = []

    def getscheduler(tid):
        if tid == 14:
            raise ProcessLookupError(tid)  # ended between listdir and the call
        return policy[tid]

    def setscheduler(tid, pol, param):
        set_calls.append((tid, pol, param.sched_priority))
        policy[tid] = pol

    monkeypatch.setattr(franky_driver.os, "listdir", lambda path: [str(t) for t in policy] + ["x"])
    monkeypatch.setattr(franky_driver.os.path, "isdir", lambda path: True)
    monkeypatch.setattr(franky_driver.os, "sched_getscheduler", getscheduler, raising=False)
    monkeypatch.setattr(franky_driver.os, "sched_setscheduler", setscheduler, raising=False)
    monkeypatch.setattr(franky_driver.os, "SCHED_FIFO", FIFO, raising=False)
    monkeypatch.setattr(franky_driver.os, "SCHED_RR", RR, raising=False)
    monkeypatch.setattr(franky_driver.os, "SCHED_OTHER", OTHER, raising=False)
    assert franky_driver.normal_priority_threads() == 2
    assert set_calls == [(11, OTHER, 0), (13, OTHER, 0)]
    assert policy == {11: OTHER, 12: OTHER, 13: OTHER, 14: FIFO, 15: OTHER}
    monkeypatch.setattr(franky_driver.os.path, "isdir", lambda path: False)  # no /proc
    assert franky_driver.normal_priority_threads() == 0


def test_franky_gives_the_connecting_thread_its_scheduling_back(sim):
    """franky's ``Robot(...)`` raises the thread that connects to ``SCHED_FIFO`` 99 where the
    process may (root, an rtprio limit). Connected without a motion (a dry run) and after
    the driver stopped, the caller's thread keeps its own policy: left at 99 it starves the
    camera thread of the interpreter lock."""
    from visadapt.drivers.franky import FrankyDriver

    before = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    with FrankyDriver(sim.hostname, "velocity") as d:
        d.read()
        assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
    with FrankyDriver(sim.hostname, "velocity", realtime=False, normal_priority=False) as d:
        d.read()  # (libfranka's priorities kept while connected: given back on stop)
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before


def test_franky_torque_streams_then_the_watchdog_is_a_robot_fault(sim):
    from visadapt.drivers.franky import FrankyDriver

    with FrankyDriver(sim.hostname, "torque") as d:
        check_driver(d)
        assert d.compensates_gravity and d.joint_names[0] == "fr3_joint1"
        t0, q0, _ = d.read()
        for _ in range(100):
            t, q, dq = d.read()
            d.send(np.zeros(7))
        # the robot's clock, 1 kHz: each read a newer state (a loaded machine may skip some)
        assert t - t0 >= 0.1 - 1e-9 and abs((t - t0) * 1000 - round((t - t0) * 1000)) < 1e-6
        assert _realtime_threads() == []  # libfranka's SCHED_FIFO 99 threads put back
        assert np.abs(q - q0).max() < 1e-2  # gravity compensated by the robot
        with pytest.raises(ShapeError):
            d.send(np.zeros(6))
        # nothing sent for longer than the 50 ms signal timeout, on the robot's clock, which
        # runs slower than the wall's on a loaded machine: wait for it, at most 20 s of wall
        deadline = time.monotonic() + 20.0
        with pytest.raises(RobotFault, match="TorqueSignalTimeout"):
            while time.monotonic() < deadline:
                time.sleep(0.05)
                d.read()
        with pytest.raises(RobotFault):  # latched: nothing more is sent
            d.send(np.zeros(7))
    with pytest.raises(DriverClosed):
        d.read()


def test_franky_velocity_moves_the_joint_and_stops(sim):
    from visadapt.drivers.franky import FrankyDriver

    with FrankyDriver(sim.hostname, "velocity") as d:
        _, q0, _ = d.read()
        v = np.zeros(7)
        v[0] = 0.2
        for _ in range(400):
            d.read()
            d.send(v)
        _, q1, _ = d.read()
        assert 0.03 < q1[0] - q0[0] < 0.1 and np.abs(q1[1:] - q0[1:]).max() < 0.01
        with pytest.raises(RobotFault, match="non-finite"):
            d.send(np.full(7, np.nan))
    with pytest.raises(InputError, match="valid are 'torque', 'velocity'"):
        FrankyDriver(sim.hostname, "position")


Q_SIM = np.array([0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785])  # franky-sim's start pose


@pytest.mark.slow
@pytest.mark.realtime  # beside another test worker on 2 cores the loop stalls past the watchdogs
@pytest.mark.parametrize("law", ["inverse-jacobian", "transpose-jacobian", "kinematic"])
def test_servo_loop_on_franky_sim_converges_within_the_torque_rate(sim, law):
    """The FR3 URDF franky-sim ships (gravity on: the driver's gravity-free copy is the
    loop's), a 30 Hz camera one frame late with 0.5 px noise computed from the simulator's
    TRUE joint state, a camera guess 5 cm and 10 % fx off, a 36 px step."""
    import os

    from visadapt import PinholeCamera
    from visadapt.camera.features import FeatureMeasurement
    from visadapt.drivers.franky import FrankyDriver
    from visadapt.runtime.frames import CameraFrames
    from visadapt.servo import ServoLoop

    urdf = os.path.join(os.path.dirname(franky_sim.__file__), "assets", "fr3.urdf")
    with pytest.warns(UserWarning, match="locked"):
        robot = load_robot(urdf, ee_frame="fr3_hand_tcp", features=[[0.0, 0.0, 0.0]])
    p0 = robot.feature_positions(Q_SIM)[0]
    true_cam = PinholeCamera.look_at(eye=p0 + [0.9, 0.3, 0.5], target=p0, fx=800)
    guess = PinholeCamera.look_at(eye=p0 + [0.95, 0.3, 0.5], target=p0, fx=880)
    measure = FeatureMeasurement(robot, true_cam)
    frames = CameraFrames(30.0, 1, 0.5, 0.0, seed=1)

    def camera(t):
        s = sim._get_state()  # the simulator's true joint state, not the driver's reading
        q, dq = np.array(s.q), np.array(s.dq)
        x, dx, _ = measure(q, dq)
        return x, frames(t, q, dq, x, dx)

    kind = "velocity" if law == "kinematic" else "torque"
    # the in-process simulator thread can stall for a while on a loaded CI machine; the
    # state watchdog is not what this test is about (5 s here, 0.5 s by default)
    with FrankyDriver(sim.hostname, kind, state_timeout=5.0) as driver:
        t, q, _ = driver.read()
        _, (x0, _, _) = camera(t)
        goal = x0 + np.array([30.0, -20.0])
        servo = ServoLoop(robot, guess, law, target=goal, driver=driver)
        assert servo.robot.model.gravity.linear.tolist() == [0.0, 0.0, 0.0]
        assert robot.model.gravity.linear[2] == pytest.approx(-9.81)  # the user's: untouched
        servo.start(q, x0, t=t)
        sent, times, err = [], [], []
        while t < servo.t0 + 6.0:
            t, q, dq = driver.read()
            x, (xm, _, t_cap) = camera(t)
            out = servo.update(t, q, dq, xm, x_time=t_cap)
            driver.send(out.driver_command)
            sent.append(out.command.copy())
            times.append(t)
            err.append(np.linalg.norm(x - goal))
    assert out.stopped is None and servo.status == "ok"
    assert np.mean(err[-1000:]) < 1.5  # px, on the TRUE image, the last second
    rate = np.abs(np.diff(sent, axis=0)).max(axis=1) / np.diff(times)
    assert rate.max() <= 1000.0  # N m/s (or rad/s^2 for the kinematic law)


class _FrozenRobot:
    """A franky ``Robot`` whose state stops coming (a cable pulled, the server hung)."""

    class state:  # noqa: N801 - franky's attribute
        q = dq = [0.0] * 7

        class time:  # noqa: N801
            @staticmethod
            def to_sec():
                return 12.0

    def recover_from_errors(self):
        pass

    def poll_motion(self):
        return False


def test_franky_state_watchdog_fires_when_no_new_state_arrives():
    from visadapt.drivers.franky import FrankyDriver

    d = FrankyDriver("frozen", state_timeout=0.05, robot=_FrozenRobot())
    t, q, _ = d.read()  # the first state is new
    assert t == 12.0 and q.shape == (7,)
    t0 = time.monotonic()
    with pytest.raises(RobotFault, match="no robot state for 0.05 s"):
        d.read()  # the same state again: no new one within the timeout
    assert time.monotonic() - t0 >= 0.05  # waited the timeout (the upper side: no hang)
    with pytest.raises(RobotFault, match="no robot state"):  # latched: nothing is sent
        d.send(np.zeros(7))
    d.stop()
    with pytest.raises(DriverClosed):
        d.read()


class _TickingRobot(_FrozenRobot):
    """A franky ``Robot`` whose second state arrives on the fourth poll."""

    def __init__(self):
        self.polls = 0

    @property
    def state(self):
        self.polls += 1
        t = 12.0 + 1e-3 * (self.polls // 4)
        return SimpleNamespace(q=[0.1] * 7, dq=[0.0] * 7, time=SimpleNamespace(to_sec=lambda: t))


@pytest.mark.parametrize("wait, pause", [("sleep", 5e-5), ("spin", 0.0)])
def test_franky_read_waits_asleep_or_spinning_with_the_lock_released(monkeypatch, wait, pause):
    import visadapt.drivers.franky as franky_driver

    d = franky_driver.FrankyDriver("ticking", robot=_TickingRobot(), wait=wait)
    t0, _, _ = d.read()
    pauses, real_sleep, me = [], time.sleep, threading.get_ident()

    def sleep(s):  # (this thread's: a simulator's thread may be sleeping too)
        if threading.get_ident() == me:
            pauses.append(s)
        real_sleep(s)

    monkeypatch.setattr(franky_driver.time, "sleep", sleep)
    t1, q, _ = d.read()  # the first state twice more, then the next one
    assert t1 > t0 and np.array_equal(q, [0.1] * 7)
    assert pauses == [pause, pause]  # (sleep(0): the lock released, no sleep)
    with pytest.raises(InputError, match="wait 'busy': valid are 'sleep', 'spin'"):
        franky_driver.FrankyDriver("ticking", robot=_TickingRobot(), wait="busy")


def test_franky_without_a_robot_is_a_typed_connection_error():
    from visadapt.drivers import CannotConnect
    from visadapt.drivers.franky import FrankyDriver

    with pytest.raises(CannotConnect, match="cannot connect"):
        FrankyDriver("127.0.0.254")


def test_a_driver_missing_a_model_joint_names_both_lists():
    from visadapt.errors import JointNotFound
    from visadapt.servo import JointMap

    robot = load_robot("paper_3dof")
    with pytest.raises(JointNotFound, match="not among the driver's joints \\['a', 'b', 'c'\\]"):
        JointMap(robot, ["a", "b", "c"])


def test_drive_runs_the_loop_in_the_safe_order_and_stops_the_arm_on_a_stop():
    from visadapt import PinholeCamera
    from visadapt.experiments.fake import FakeTracker
    from visadapt.servo import ServoLoop
    from visadapt.servo.run import drive

    robot = load_robot("paper_3dof")
    q0 = np.array([1.0, 0.8, -1.0])
    p0 = robot.feature_positions(q0)[0]
    cam = PinholeCamera.look_at(eye=p0 + [1.5, 0.4, 0.6], target=p0, fx=800)
    driver = FakeDriver(robot, "velocity", rate=250.0, q0=q0)
    tracker = FakeTracker(driver, cam, rate=50.0, latency_frames=1)
    x0 = cam.project(robot.feature_positions(q0)).ravel()
    servo = ServoLoop(robot, cam, "kinematic", target=x0 + [10.0, -5.0], driver=driver)
    assert servo.control_period == driver.period and servo.safety is not None
    out = drive(servo, driver, tracker, 1.0)
    assert out.stopped is None and driver.stopped and driver.sent == servo.updates
    assert servo.counters()["frames"] >= 49
    # occluded from now on: the tracker-lost stop, the safe command, then the arm is stopped
    driver2 = FakeDriver(robot, "velocity", rate=250.0, q0=q0)
    lost = FakeTracker(driver2, cam, rate=50.0)
    lost.poll = lambda: (np.full(2, np.nan), driver2.time)
    lost.wait = lambda: (x0, driver2.time)
    servo2 = ServoLoop(robot, cam, "kinematic", target=x0 + [10.0, -5.0], driver=driver2)
    out = drive(servo2, driver2, lost, 5.0)
    assert "tracker lost" in out.stopped and not out.command.any() and driver2.stopped
    assert servo2.status.startswith("aborted: safety stop")


@pytest.mark.realtime  # (a 1 kHz loop: beside another test worker it measures the other worker)
def test_bench_row_times_update_inside_the_1khz_loop_on_franky_sim(sim):
    from visadapt.experiments.bench.realtime import format_realtime, franky_row

    row = franky_row(sim, "kinematic", 0.3)
    # at most one tick per 1 kHz state of the robot's clock; how many the loop kept up with
    # depends on the machine (states it was too slow for are skipped, and counted as late)
    assert row["status"] == "ok" and 0.3 * 1000 / 3 <= row["ticks"] <= 0.3 * 1000 + 5
    assert 0 < row["median_us"] <= row["p99_us"] <= row["max_us"]
    assert 0 < row["cpu_median_us"] <= row["cpu_p99_us"]
    assert 0 <= row["waited_pct"] <= 100 and 0 <= row["preempted_pct"] <= 100
    line = format_realtime([row])[-1]
    assert "kinematic" in line and f"median {row['median_us']:>6.1f} µs" in line


def test_replayed_rows_split_the_update_into_the_step_and_the_rest():
    from visadapt.experiments.bench.realtime import format_replayed, replayed_row

    row = replayed_row("kinematic", seconds=0.05, gap_s=2e-4, rounds=1)
    assert row["ticks"] >= 50
    for mode in ("hot", "gap", "spin"):  # the law's step is part of the update
        assert 0 < row[f"{mode}_step_us"] < row[f"{mode}_update_us"]
    line = format_replayed([row])[-1]
    assert f"hot {row['hot_update_us']:>6.1f} / {row['hot_step_us']:>5.1f}" in line
    assert f"spin {row['spin_update_us']:>6.1f} / {row['spin_step_us']:>5.1f}" in line


def test_bench_row_says_so_without_franky_sim(monkeypatch):
    import sys

    from visadapt.experiments.bench.realtime import MISSING, format_realtime, franky_rows

    monkeypatch.setitem(sys.modules, "franky_sim", None)  # (import franky_sim: ImportError)
    rows = franky_rows(quick=True)
    assert rows == [{"case": "franky_sim_1khz", "skipped": MISSING}]
    assert "franky-sim or franky not installed" in format_realtime(rows)[-1]
