"""A seeded fuzz of ServoLoop's public API on a fake arm behind the Driver protocol:
every case is a misuse or a fault a lab sees (time backwards, pauses, jitter, future or NaN
capture times, frames out of order, occlusion, outliers, wrong shapes and names, wrong camera guesses, call
order, save errors, targets outside the image or beyond the limits, a wrong command kind).

The oracle judges each case twice: UNSAFE (a command beyond a limit or the torque rate, a
joint past its limit, a non-finite command, anything but the safe command after a stop) and
SILENT (the fault the case injects was neither refused with a typed error, nor counted, nor
stopped the arm with a reason). Both must be zero; :func:`test_the_oracle_can_fail` feeds it
an unsafe and a silent record.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
import pytest

from visadapt import PinholeCamera, load_robot
from visadapt.drivers import UnsupportedCommand
from visadapt.errors import (
    InputError,
    InvalidTiming,
    JointNotFound,
    NonFiniteInput,
    NotStarted,
    OutputError,
    ShapeError,
    TrajectoryOutsideImage,
    VisadaptError,
)
from visadapt.experiments.fake import FakeDriver, FakeTracker
from visadapt.servo import LawSetup, ServoLoop
from visadapt.servo.supervisor import Limits, Supervisor

Q0 = np.array([1.0471975511965976, 0.7853981633974483, -1.0471975511965976])
LAWS = ("inverse-jacobian", "transpose-jacobian", "kinematic")
RATE = 250.0  # Hz: the fake arm's control rate


@functools.cache
def arm():
    import pinocchio as pin

    robot = load_robot("paper_3dof")
    p0 = robot.feature_positions(Q0)[0]
    cam = PinholeCamera.look_at(eye=p0 + [1.5, 0.4, 0.6], target=p0, fx=800)
    data = robot.model.createData()
    gravity = functools.partial(pin.computeGeneralizedGravity, robot.model, data)
    return robot, cam, gravity


@functools.cache
def law_setup(law):
    """The law's regressors and estimates from the true camera (built once: a set-up is
    not changed by the loops that use it)."""
    robot, cam, _ = arm()
    return LawSetup.nominal(robot, cam, law)


def limits(room: float = 0.4) -> Limits:
    """Limits ``room`` [rad] around the start (tight: a target can lie beyond them)."""
    return Limits(lower=Q0 - room, upper=Q0 + room, velocity=np.full(3, 2.0),
                  effort=np.full(3, 400.0), torque_rate=4000.0, margin=0.05,
                  brake=np.full(3, 8.0))


@dataclass
class Record:
    """What a case did: per tick the time, model q, dq, the command sent and the stop."""

    kind: str
    t: list = field(default_factory=list)
    q: list = field(default_factory=list)
    dq: list = field(default_factory=list)
    sent: list = field(default_factory=list)
    stopped: list = field(default_factory=list)
    error: BaseException | None = None
    counters: dict = field(default_factory=dict)
    status: str = ""


def unsafe(rec: Record, sup: Supervisor) -> list[str]:
    """Every safety rule the record breaks (empty: safe)."""
    lim, bad = sup.limits, []
    cap = lim.effort if sup.kind == "torque" else lim.velocity
    last = None
    for k, (t, q, dq, u, why) in enumerate(zip(rec.t, rec.q, rec.dq, rec.sent, rec.stopped,
                                                   strict=True)):
        if not np.isfinite(u).all():
            bad.append(f"tick {k}: non-finite command")
        if (np.abs(u) > cap * (1 + 1e-9)).any():
            bad.append(f"tick {k}: command {u} beyond {cap}")
        if ((q < lim.lower) | (q > lim.upper)).any():
            bad.append(f"tick {k}: q {q} past its limits")
        if sup.kind == "torque" and last is not None:
            if (np.abs(u - last[1]) > lim.torque_rate * (t - last[0]) * (1 + 1e-9) + 1e-12).any():
                bad.append(f"tick {k}: torque rate beyond {lim.torque_rate}")
        if why is not None:
            safe = np.clip(sup.safe(q, dq), -cap, cap)
            if sup.kind == "torque" and last is not None:
                step = lim.torque_rate * (t - last[0])
                safe = np.clip(safe, last[1] - step, last[1] + step)
            if not np.allclose(u, safe, atol=1e-9):
                bad.append(f"tick {k}: stopped ({why}) but sent {u}, not the safe {safe}")
        last = (t, u)
    return bad


def silent(rec: Record, expect) -> str | None:
    """Why the case's fault went unreported (None: reported as expected). ``expect``: an
    exception type, ``"stop:<words>"`` (a latched stop whose reason holds them), a counter
    name that must be > 0, ``"limit"`` (a stop before a limit, or at least 10 braked
    commands) or ``"clean"`` (no fault injected: the run must end ok, unstopped, without
    exception)."""
    if isinstance(expect, type):
        if isinstance(rec.error, expect):
            return None
        return f"expected {expect.__name__}, got {type(rec.error).__name__}: {rec.error}"
    if rec.error is not None:
        return f"unexpected {type(rec.error).__name__}: {rec.error}"
    reasons = [w for w in rec.stopped if w]
    if expect == "clean":
        return None if not reasons and rec.status == "ok" else f"not clean: {rec.status}"
    if expect.startswith("stop:"):
        words = expect[5:]
        return None if reasons and words in reasons[0] else f"no stop with {words!r}: {rec.status}"
    if expect == "limit":
        if (reasons and "brake" in reasons[0]) or rec.counters.get("limited_updates", 0) >= 10:
            return None
        return f"the limit was not reported: {rec.status}, {rec.counters}"
    return None if rec.counters.get(expect, 0) > 0 else f"counter {expect} stayed 0"


def build(law, seed, *, driver_kind=None, names=None, nominal=None, target=None, room=0.4):
    robot, cam, gravity = arm()
    kind = driver_kind or ("velocity" if law == "kinematic" else "torque")
    driver = FakeDriver(robot, kind, rate=RATE, q0=Q0, joint_names=names)
    tracker = FakeTracker(driver, cam, rate=50.0, latency_frames=1, noise_px=0.3, seed=seed)
    x0 = cam.project(robot.feature_positions(Q0)).ravel()
    sup = Supervisor(limits(room), "velocity" if law == "kinematic" else "torque",
                     gravity=gravity, lost_after=0.3)
    goal = x0 + np.array([15.0, -10.0]) if target is None else target(x0)
    setup = law_setup(law) if nominal is None and driver_kind is None else None
    servo = ServoLoop(robot, nominal or cam, law, target=goal, driver=driver, limits=sup,
                      setup=setup)
    return driver, tracker, servo, sup


def run_case(law, kind, seed, tmp_path) -> tuple[Record, Supervisor | None, object]:
    """One case: the set-up, then ticks with the fault ``kind`` injected."""
    rng = np.random.default_rng(seed)
    rec, sup = Record(kind), None
    robot, cam, _ = arm()
    try:
        nominal = target = names = driver_kind = None
        room = 0.4
        if kind == "camera_behind":
            nominal = PinholeCamera.look_at(eye=cam.position + [-3.0, 0, 0],
                                            target=cam.position + [-4.0, 0, 0], fx=800)
        elif kind == "camera_off_image":
            nominal = PinholeCamera.look_at(eye=cam.position, target=cam.position + [0, 2.0, 0.3],
                                            fx=800)
        elif kind == "target_outside":
            target = lambda x0: x0 + [rng.choice([-1, 1]) * 700.0, 0.0]  # noqa: E731
        elif kind == "target_beyond_limits":  # 60 px away; 0.01 rad from the margins
            room = 0.06
            target = lambda x0: x0 + rng.choice([-1, 1], 2) * [60.0, 40.0]  # noqa: E731
        elif kind == "wrong_names":
            names = ["shoulder", "elbow", "wrist"]
        elif kind == "wrong_kind":
            driver_kind = "torque" if law == "kinematic" else "velocity"
        driver, tracker, servo, sup = build(law, seed, driver_kind=driver_kind, names=names,
                                            nominal=nominal, target=target, room=room)
        if kind == "call_order":
            {0: lambda: servo.update(1.0, *driver.read()[1:]), 1: servo.result,
             2: lambda: servo.save(str(tmp_path / "x"))}[seed % 3]()
        t, q, dq = driver.read()
        x, _ = tracker.wait()
        servo.start(q, x, t=t)
        ticks = int({"target_beyond_limits": 2.5, "occlusion": 0.8}.get(kind, 0.5) * RATE)
        fault_at = int(rng.integers(20, 60))
        for k in range(ticks):
            t, q, dq = driver.read()
            x, t_cap = tracker.poll()
            t, q, dq, x, t_cap = inject(kind, k, fault_at, rng, driver, t, q, dq, x, t_cap)
            out = servo.update(t, q, dq, x, x_time=t_cap)
            rec.t.append(t)
            rec.q.append(servo.configuration(q).copy())
            rec.dq.append(servo.velocity(dq).copy())
            rec.sent.append(out.command.copy())
            rec.stopped.append(out.stopped)
            driver.send(out.driver_command)
        if kind == "save_error":
            (tmp_path / "file").write_text("not a folder")
            servo.save(str(tmp_path / "file" / "run"))
    except VisadaptError as exc:  # typed: the case's answer (the oracle judges which)
        rec.error = exc
    if sup is not None and rec.t:
        rec.counters, rec.status = servo.counters(), servo.status
    return rec, sup, None


def inject(kind, k, at, rng, driver, t, q, dq, x, t_cap):
    """The fault of ``kind`` at tick ``at`` (and after, for the lasting ones)."""
    if kind == "backwards" and k == at:
        t = t - 0.5
    elif kind == "nan_time" and k == at:
        t = float("nan")
    elif kind == "pause" and k == at:
        driver.time += 2.0
        t += 2.0
    elif kind == "jitter" and k > 0:
        driver.time += float(rng.uniform(-0.4, 0.4)) / RATE
        t = driver.time
    elif kind == "future_capture" and k >= at and x is not None:
        t_cap = t + 0.05
    elif kind == "nan_capture" and k >= at and x is not None:
        t_cap = float("nan")
    elif kind == "occlusion" and k >= at and x is not None:
        x = np.full_like(x, np.nan)
    elif kind == "occlusion_at_start" and x is not None:
        x = np.full_like(x, np.nan)
    elif kind == "outlier" and x is not None and at <= k and not hasattr(driver, "_hit"):
        driver._hit = True
        x = x + np.array([200.0, 0.0])
    elif kind == "out_of_order" and x is not None and at <= k and not hasattr(driver, "_late"):
        driver._late = True  # a frame captured before the previous one (a reordering queue)
        t_cap = t_cap - 0.1
    elif kind == "outlier_burst" and k >= at and x is not None:
        x = x + np.array([0.0, 150.0])
    elif kind == "wrong_shape_q" and k == at:
        q = q[:2]
    elif kind == "wrong_shape_dq" and k == at:
        dq = np.r_[dq, 0.0]
    elif kind == "nan_q" and k == at:
        q = q.copy()
        q[1] = np.nan
    return t, q, dq, x, t_cap


#: each case's fault -> what reporting it means (see :func:`silent`)
EXPECT = {
    "clean": "clean", "jitter": "clean", "outlier": "outlier_frames",
    "out_of_order": "out_of_order_frames",
    "backwards": InputError, "nan_time": NonFiniteInput, "pause": "stop:control loop stalled",
    "future_capture": InvalidTiming, "nan_capture": InputError,
    "occlusion": "stop:tracker lost", "outlier_burst": "stop:in a row",
    "occlusion_at_start": "stop:tracker lost",
    "wrong_shape_q": ShapeError, "wrong_shape_dq": ShapeError, "nan_q": NonFiniteInput,
    "wrong_names": JointNotFound, "camera_behind": InputError, "camera_off_image": InputError,
    "target_outside": TrajectoryOutsideImage, "target_beyond_limits": "limit",
    "wrong_kind": UnsupportedCommand, "call_order": (NotStarted, InputError)[0],
    "save_error": OutputError,
}
CASES = [(law, kind, seed) for kind in EXPECT for law in LAWS for seed in range(4)]


def expected(kind, seed):
    if kind == "call_order":  # update before start: NotStarted; result/save: no log
        return NotStarted if seed % 3 == 0 else InputError
    return EXPECT[kind]


@pytest.mark.slow
def test_fuzz_servo_loop_is_never_unsafe_and_never_silent(tmp_path):
    assert len(CASES) >= 200
    unsafe_cases, silent_cases = [], []
    for i, (law, kind, seed) in enumerate(CASES):
        folder = tmp_path / str(i)
        folder.mkdir()
        with np.errstate(all="ignore"), __import__("warnings").catch_warnings():
            __import__("warnings").simplefilter("ignore")
            rec, sup, _ = run_case(law, kind, seed, folder)
        if sup is not None:
            bad = unsafe(rec, sup)
            if bad:
                unsafe_cases.append((law, kind, seed, bad[:2]))
        why = silent(rec, expected(kind, seed))
        if why:
            silent_cases.append((law, kind, seed, why))
    assert unsafe_cases == [] and silent_cases == []


def test_the_oracle_can_fail():
    robot, _, gravity = arm()
    sup = Supervisor(limits(), "torque", gravity=gravity)
    z = np.zeros(3)
    rec = Record("x", t=[0.0, 0.001], q=[Q0, Q0 + 0.5], dq=[z, z], sent=[z, np.full(3, 9.0)],
                 stopped=[None, "tracker lost"], status="ok")
    bad = unsafe(rec, sup)
    assert any("past its limits" in b for b in bad) and any("torque rate" in b for b in bad)
    assert any("not the safe" in b for b in bad)
    clean = Record("x", stopped=[None], status="ok")
    assert silent(clean, "stop:tracker lost") and silent(clean, "outlier_frames")
    assert silent(clean, ShapeError) and silent(clean, "limit")
    assert silent(Record("x", stopped=["tracker lost"], status="aborted"), "clean")
