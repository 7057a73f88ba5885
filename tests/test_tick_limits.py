"""The servo tick's compiled checks and limits send what the exact checks send.

:class:`~visadapt.servo.tick_limits.TickLimits` is the loop's fast path for the output guard,
the command limits and the supervisor. Seeded random ticks (near the position, speed, effort
and torque-rate limits, image errors near the guard's bound, non-finite outputs) go through
both routes from the same supervisor state: where the fast path answers, the command, the
clipped joints, the supervisor's next state and the counters are equal to the exact route's;
where it declines, it has changed nothing, and every tick the exact route stops or aborts on
is one it declines.
"""

from __future__ import annotations

import numpy as np
import pytest

from visadapt import load_robot
from visadapt._numerics.jit import numba_available
from visadapt.runtime.guard import Abort, Guard
from visadapt.servo.build import command_limits
from visadapt.servo.loop import ServoLoop
from visadapt.servo.safety import LoopSafety
from visadapt.servo.supervisor import Limits, Supervisor
from visadapt.servo.tick_limits import TickLimits, limit_tick, warm_tick

Q0 = np.array([0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785])


class _Loop:
    """What the two routes read from and count in the servo loop."""

    def __init__(self, limits, safety):
        self.limits, self._neg_limits = limits, -limits
        self._clips = bool(np.isfinite(limits).any())
        self._inv_limits = np.where(np.isfinite(limits), 1.0 / limits, 0.0)
        self._no_clip = np.zeros(limits.size, bool)
        self.safety, self.clipped_updates, self.run_status, self.t0 = safety, 0, "ok", 0.0


def _setup(kind: str, driver: bool):
    warm_tick()  # (as the loop's construction does: loaded, then no compiling)
    robot = load_robot("fr3")
    sup = Supervisor(Limits.from_model(robot.model, torque_rate=1000.0), kind)
    safety = LoopSafety(robot, None, kind, supervisor=sup) if driver else None
    lim = command_limits(robot.model, kind, safety.command_limits() if driver else None)
    return robot, sup, safety, lim, Guard(10.0, 300.0, -np.inf)


def _tick(rng, sup, kind):
    lim = sup.limits
    q = Q0 + rng.normal(0, 0.2, 7)
    if rng.random() < 0.3:  # near a position limit
        i = rng.integers(7)
        q[i] = lim.upper[i] - lim.margin - rng.uniform(-0.01, 0.05)
    dq = rng.uniform(-1.0, 1.0, 7) * lim.velocity * rng.choice([0.05, 0.5, 1.15])
    cap = lim.effort if kind == "torque" else lim.velocity
    cmd = rng.uniform(-1.0, 1.0, 7) * cap * rng.choice([0.01, 0.5, 1.3])
    rates = rng.normal(0, 1.0, 12)
    x_d = rng.uniform(100, 500, 2)
    x = x_d + rng.normal(0, 1, 2) * rng.choice([5.0, 212.0, 400.0])
    if rng.random() < 0.05:
        (cmd if rng.random() < 0.5 else rates)[rng.integers(3)] = np.nan
    last = cmd + rng.normal(0, 1, 7) * rng.choice([0.0, 0.5, 3.0])
    return q, dq, cmd, rates, x, x_d, last


def _exact(loop, guard, t, q, dq, cmd, rates, x, x_d):
    try:
        guard.output(cmd, rates, x, x_d)
    except Abort:
        return None
    return ServoLoop._limited(loop, cmd, t, q, dq)


@pytest.mark.skipif(not numba_available(), reason="the fast path runs the compiled kernel")
@pytest.mark.parametrize("kind, driver", [("torque", True), ("velocity", True),
                                          ("torque", False)])
@pytest.mark.parametrize("plain", [False, True])
def test_the_fast_path_sends_what_the_exact_checks_send(kind, driver, plain):
    robot, sup, safety, lim, guard = _setup(kind, driver)
    fast = TickLimits(lim, guard, safety, "numba")
    if plain:  # the kernel's source run as Python: the same decisions as compiled
        fast.kernel = limit_tick
    rng = np.random.default_rng(7)
    taken = declined = 0
    for k in range(150):
        q, dq, cmd, rates, x, x_d, last = _tick(rng, sup, kind)
        t = 1.0 + 1e-3 * k
        st0 = None
        if driver:
            st0 = sup.start(t - 1e-3, Q0)._replace(last=last)
        loop_e, loop_f = _Loop(lim, safety), _Loop(lim, safety)
        if driver:
            safety.state = st0
        exact = _exact(loop_e, guard, t, q, dq, cmd, rates, x, x_d)
        st_e = safety.state if driver else None
        if driver:
            safety.state = st0
        out = fast(loop_f, t, q, dq, cmd, rates, x, x_d)
        if out is None:
            declined += 1
            assert loop_f.clipped_updates == 0 and (not driver or safety.state is st0)
            continue
        taken += 1
        assert exact is not None, "the fast path answered where the guard aborts"
        assert np.array_equal(out[0], exact[0]) and np.array_equal(out[1], exact[1])
        assert loop_f.clipped_updates == loop_e.clipped_updates
        if driver:
            st_f = safety.state
            assert st_e.stopped is None and st_f.stopped is None
            assert np.array_equal(st_f.last, st_e.last) and st_f.t == st_e.t
            assert (st_f.limited, st_f.t_frame, st_f.outliers) == (st_e.limited, st_e.t_frame,
                                                                 st_e.outliers)
    assert taken >= 40 and declined >= 10, (taken, declined)


@pytest.mark.skipif(not numba_available(), reason="the compiled kernel")
def test_other_array_types_take_the_exact_route():
    robot, sup, safety, lim, guard = _setup("torque", True)
    fast = TickLimits(lim, guard, safety, "numba")
    safety.state = sup.start(0.0, Q0)
    q = np.array(Q0)
    q.flags.writeable = False  # (a read-only array: not the compiled signature)
    assert fast(_Loop(lim, safety), 1e-3, q, np.zeros(7), np.zeros(7), np.zeros(12),
                np.zeros(2), np.zeros(2)) is None
    assert TickLimits(lim, guard, safety, "numpy").kernel is None


def _replay(law: str, kind: str, exact: bool, setup=None):
    """0.2 s of a closed loop on the fake arm (supervisor on, noisy 50 Hz camera one frame late, a
    step target), every tick's outputs; ``exact``: the fast path switched off."""
    from visadapt import PinholeCamera
    from visadapt.experiments.fake import FakeDriver, FakeTracker
    from visadapt.servo.run import drive

    robot = load_robot("paper_3dof")
    q0 = np.array([1.0, 0.8, -1.0])
    p0 = robot.feature_positions(q0)[0]
    cam = PinholeCamera.look_at(eye=p0 + [1.5, 0.4, 0.6], target=p0, fx=800)
    driver = FakeDriver(robot, kind, q0=q0)
    tracker = FakeTracker(driver, cam, rate=50.0, latency_frames=1, noise_px=0.5, seed=3)
    x0 = cam.project(robot.feature_positions(q0)).ravel()
    servo = ServoLoop(robot, cam, law, target=x0 + [40.0, -25.0], driver=driver, setup=setup)
    if exact:
        servo._fast.kernel = None
    answered, call = [], servo._fast.__call__

    def counted(*a):
        out = call(*a)
        answered.append(out is not None)
        return out

    servo._fast = type("Counted", (), {"__call__": staticmethod(counted)})()
    ticks = []
    drive(servo, driver, tracker, 0.2, on_tick=lambda out, t, q: ticks.append(
        (t, out.command.copy(), out.driver_command.copy(), out.clipped.copy(), out.x.copy(),
         out.measurement, out.adapting, out.stopped)))
    return ticks, servo, float(np.mean(answered))


@pytest.mark.skipif(not numba_available(), reason="the fast path runs the compiled kernel")
@pytest.mark.parametrize("law, kind", [("inverse-jacobian", "torque"), ("kinematic", "velocity")])
def test_a_closed_loop_replays_the_same_through_the_kernel_and_the_exact_checks(law, kind):
    """The same ticks through the loop with the compiled limits and with the Python checks:
    every command (model and driver order), clipped joint, image, measurement, stop, the
    status, the counters and the log are equal, and the fast path answered most ticks."""
    fast, servo_f, share = _replay(law, kind, exact=False)
    slow, servo_s, none = _replay(law, kind, exact=True, setup=servo_f.setup)
    assert share > 0.9 and none == 0.0, (share, none)
    assert len(fast) == len(slow) > 150
    for a, b in zip(fast, slow, strict=True):
        assert a[0] == b[0] and a[5:] == b[5:]
        for u, v in zip(a[1:5], b[1:5], strict=True):
            assert np.array_equal(u, v)
    assert servo_f.status == servo_s.status and servo_f.counters() == servo_s.counters()
    assert servo_f.safety.state.limited == servo_s.safety.state.limited
    rf, rs = servo_f.result(), servo_s.result()
    for name in ("q", "dq", "tau", "x", "estimates"):
        if hasattr(rf, name):
            assert np.array_equal(getattr(rf, name), getattr(rs, name), equal_nan=True), name


@pytest.mark.skipif(not numba_available(), reason="the compiled kernel")
def test_a_clipped_command_is_not_the_next_ticks_scratch():
    robot, sup, safety, lim, guard = _setup("torque", False)
    fast = TickLimits(lim, guard, None, "numba")
    big = 2.0 * np.where(np.isfinite(lim), lim, 1.0)
    args = (np.array(Q0), np.zeros(7))
    first = fast(_Loop(lim, None), 1e-3, *args, big, np.zeros(12), np.zeros(2), np.zeros(2))
    kept = first[0].copy(), first[1].copy()
    second = fast(_Loop(lim, None), 2e-3, *args, -big, np.zeros(12), np.zeros(2), np.zeros(2))
    assert first[1].any() and np.array_equal(second[0], -first[0])
    assert np.array_equal(first[0], kept[0]) and np.array_equal(first[1], kept[1])


@pytest.mark.skipif(not numba_available(), reason="the compiled kernel")
def test_the_compiled_state_test_passes_only_what_numpys_passes():
    from visadapt._numerics.jit import compiled
    from visadapt.servo.tick_limits import state_within

    warm_tick()
    fns = (compiled()["visadapt.servo.tick_limits"].state_within, state_within)
    rng = np.random.default_rng(11)
    bound2, clear = 4.0, 0
    for k in range(300):
        q = Q0 + rng.normal(0, 1.0, 7)
        dq = rng.normal(size=7)
        scale = rng.choice([0.5, 1.0 - 1e-12, 1.0, 1.0 + 1e-12, 2.0])
        dq *= 2.0 * scale / np.linalg.norm(dq)
        bad = k % 10 == 0
        if bad:
            (q if k % 20 else dq)[k % 7] = rng.choice([np.nan, np.inf, 1e200])
        with np.errstate(over="ignore", invalid="ignore"):  # (1e200 squared)
            numpy_ok = dq.dot(dq) <= bound2 and np.isfinite(q.dot(q))
            oks = [fn(q, dq, bound2) for fn in fns]
        for ok in oks:
            assert numpy_ok or not ok, (k, q, dq)  # never passes what numpy stops
            if scale == 0.5 and not bad:  # a clear case: passed (the loop's usual route)
                assert ok, (k, q, dq)
                clear += 1
    assert clear >= 80
