"""A servo loop closed around a plant and a camera: the simulator as loop + plant + sensor.

:func:`run_servo` plays the role of the user's control loop: every control period it reads
the plant's joint state, asks the sensor whether a camera frame arrived, calls
:meth:`ServoLoop.update <visadapt.servo.ServoLoop.update>`, sends the command to the plant
and lets the period pass; the true image (from the TRUE camera) is logged beside what the
loop saw. With :class:`~visadapt.runtime.frames.TrueImage` and the Pinocchio plant it reproduces
:func:`visadapt.sim.simulate` (sampled mode, ideal sensor); any
:class:`~visadapt.sim.Plant` (MuJoCo, a driver) and any sensor with the
:class:`~visadapt.runtime.frames.CameraFrames` interface (rendered marker images, :mod:`visadapt.vision`) can stand in.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..camera.features import FeatureMeasurement
from ..errors import Diverged, InputError
from ..runtime.frames import TrueImage

__all__ = ["run_servo", "drive"]


def run_servo(servo, plant, camera, duration: float, q0, dq0=None, *, t0: float = 0.0,
              sensor=None):
    """Drive ``plant`` with ``servo`` for ``duration`` [s] at its control period.

    Args:
        servo: a :class:`~visadapt.servo.ServoLoop` (not started; started here at ``t0``).
        plant: a :class:`~visadapt.sim.Plant` of the servo's command kind.
        camera: the TRUE camera (truth for the log and for the sensor).
        q0 (nq,) [rad], dq0 (nv,) [rad/s]: the plant's start state.
        t0: the clock at the start [s] (any value: the loop runs on t - t0).
        sensor: :class:`~visadapt.runtime.frames.TrueImage` (default) or a
            :class:`~visadapt.runtime.frames.CameraFrames`-like sensor.

    Returns:
        the servo's :class:`~visadapt.sim.SimulationResult` (true image logged;
        status "aborted: ..." when it diverged).
    """
    if plant.kind != servo.command_kind:
        raise InputError(f"plant kind {plant.kind!r} does not match the law's command "
                         f"{servo.command_kind!r}")
    sensor = sensor or TrueImage()
    sensor.reset()
    measure = FeatureMeasurement(servo.robot, camera)
    q0 = np.asarray(q0, dtype=float)
    plant.reset(q0.copy(), np.zeros(plant.model.nv) if dq0 is None else np.asarray(dq0, float))
    Tc = servo.control_period
    last = int(math.floor(duration / Tc + 1e-9))
    wall0 = time.perf_counter()
    update, hold, advance = servo.update, plant.hold, plant.advance
    with np.errstate(all="ignore"):
        for k in range(last + 1):
            t = t0 + k * Tc
            q, dq = plant.q, plant.dq
            x, dx, z = measure(q, dq)
            xm, dxm, t_cap = sensor(t, q, dq, x, dx)
            if k == 0:
                if xm is None or not np.isfinite(xm).all():
                    raise InputError("the sensor delivered no image at the start")
                servo.start(q, xm, t)
            try:
                out = update(t, q, dq, xm if k else None, dxm, x_time=t_cap)
            except Diverged:
                break
            if k == 0:
                truth = servo.log.truth
            truth(x, dx, z)
            hold(out.command)
            if k == last:
                break
            advance(Tc)
    res = servo.result()
    res.metadata.update(plant=plant.describe(), sensors=sensor.describe(),
                        wall_time_s=time.perf_counter() - wall0, servo_wall_time_s=servo.wall)
    return res


def drive(servo, driver, tracker, duration: float, *, send: bool = True, clock=None,
          on_tick=None):
    """Run ``servo`` on a real (or protocol-simulated) arm for ``duration`` [s] of the
    robot's clock: the loop a user would write, with the safety order right.

    The first frame with the marker is waited for, the loop is started on it (kernels are
    loaded when the loop was built, so the start takes milliseconds), and only then is the
    first command sent (a Franka's torque watchdog starts with the motion). Every tick:
    ``driver.read()``, ``tracker.poll()``, ``servo.update``, ``driver.send`` (not with
    ``send=False``: a dry run, everything but moving). After a safety stop the safe command
    is sent until the arm has been at rest (every joint below 0.01 rad/s) for 0.2 s. The
    driver is stopped on every exit (end, Diverged, a robot fault, Ctrl+C); the loop's log
    is kept.

    Args:
        servo: a :class:`~visadapt.servo.ServoLoop` built with ``driver=driver``.
        driver: a :class:`~visadapt.drivers.Driver`; tracker: ``poll() -> (x, t_cap)`` and
            ``wait()`` (e.g. :class:`visadapt.vision.capture.MarkerTracker`).
        clock: a :class:`visadapt.vision.capture.ClockMap` fed ``(robot time, now)`` every
            tick (the tracker maps its capture times through it), or None. A mapped capture
            time up to 0.1 s after the tick's time is the map's error (the frame was grabbed
            before it was polled): it is taken as the tick's time; later is InvalidTiming.
        on_tick: ``on_tick(out, t, q)`` after each update and send, with the tick's robot
            time [s] and the driver's joint angles [rad] (a viewer, a progress line; it
            must return at once), or None.

    Returns:
        the last :class:`~visadapt.servo.ServoCommand` (None if the loop never ran).
    """
    out = rest = None
    with driver:
        t, q, _ = driver.read()
        if clock is not None:
            clock.add(t)
        x, _ = tracker.wait()
        t, q, _ = driver.read()
        servo.start(q, x, t=t)
        end = servo.t0 + float(duration)
        while t < end:
            t, q, dq = driver.read()
            if clock is not None:
                clock.add(t)
            x, t_cap = tracker.poll()
            if clock is not None and t_cap is not None and t < t_cap < t + 0.1:
                t_cap = t  # grabbed since the read: at or before now (the map's error)
            out = servo.update(t, q, dq, x, x_time=t_cap)
            if send:
                driver.send(out.driver_command)
            if on_tick is not None:
                on_tick(out, t, q)
            if out.stopped is not None:  # the safe command until the arm is at rest
                rest = rest if rest is not None and float(np.abs(dq).max()) < 0.01 else t
                if not send or t - rest > 0.2:
                    break
    return out
