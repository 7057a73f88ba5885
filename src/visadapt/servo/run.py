"""A servo loop closed around a plant and a camera: the simulator as loop + plant + sensor.

:func:`run_servo` plays the role of the user's control loop: every control period it reads
the plant's joint state, asks the sensor whether a camera frame arrived, calls
:meth:`ServoLoop.update <visadapt.servo.ServoLoop.update>`, sends the command to the plant
and lets the period pass; the true image (from the TRUE camera) is logged beside what the
loop saw. With :class:`TrueImage` and the Pinocchio plant it reproduces
:func:`visadapt.simulation.simulate` (sampled mode, ideal sensor); any
:class:`~visadapt.simulation.Plant` (MuJoCo, a driver) and any sensor with the
:class:`CameraFrames` interface (rendered marker images, :mod:`visadapt.vision`) can stand in.
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np

from ..errors import Diverged, InputError, InvalidTiming
from ..simulation.sensors import FeatureMeasurement

__all__ = ["run_servo", "TrueImage", "CameraFrames"]


class TrueImage:
    """The ideal sensor: the true x and dx at every control instant."""

    def reset(self) -> None:
        """Nothing to forget."""

    def __call__(self, t, q, dq, x, dx):
        """``(x [px], dx [px/s], capture time [s])`` delivered at ``t`` [s]."""
        return x, dx, t

    def describe(self) -> dict:
        """JSON-ready description for the run metadata (an ideal camera)."""
        return {"kind": "true image", "velocity": "model"}


class CameraFrames:
    """A camera at ``rate`` [Hz] delivering the true positions only (no velocity), each
    ``latency_frames`` frames late, with Gaussian ``noise_px`` [px] and a fraction
    ``drop`` of frames lost (delivered as NaN), seeded.

    Frames are captured on the camera's own clock (at the first call, then from ``phase`` [s]
    plus one period after it every ``1/rate``), not at control ticks. The first call returns the first capture at once
    (the loop starts on a frame, as a real one waits for one).
    """

    def __init__(self, rate: float = 30.0, latency_frames: int = 0, noise_px: float = 0.0,
                 drop: float = 0.0, seed: int = 0, phase: float = 0.0):
        if not (math.isfinite(rate) and rate > 0):
            raise InvalidTiming(f"camera rate must be > 0 Hz, got {rate!r}")
        if int(latency_frames) != latency_frames or latency_frames < 0:
            raise InputError(f"latency_frames must be an integer >= 0, got {latency_frames!r}")
        if not (0.0 <= drop < 1.0):
            raise InputError(f"drop must be in [0, 1), got {drop!r}")
        self.period = 1.0 / float(rate)
        self.latency_frames = int(latency_frames)
        self.noise_px, self.drop, self.seed, self.phase = float(noise_px), float(drop), seed, phase
        self.reset()

    def reset(self) -> None:
        """Forget the frames, restart the clock and the noise."""
        self.rng = np.random.default_rng(self.seed)
        self._queue = deque()
        self._next = None
        self._started = False
        self._queue_started = False

    def capture(self, q, x_true) -> np.ndarray:
        """The image the camera's tracker reports for a frame at state ``q`` with true image
        ``x_true`` [px] (NaN when lost); a subclass renders and detects here."""
        xm = np.array(x_true, dtype=float)
        if self.noise_px > 0:
            xm += self.rng.normal(0.0, self.noise_px, xm.shape)
        if self.drop and self._queue_started and self.rng.random() < self.drop:
            xm[:] = np.nan  # (never the first frame: the loop starts on it)
        self._queue_started = True
        return xm

    def __call__(self, t, q, dq, x, dx):
        """``(x or None, None, capture time)``: the frame that becomes available at ``t``
        (captured ``latency_frames`` periods earlier), or None."""
        if self._next is None:  # a first capture now, then on the camera's clock
            self._queue.append((t, self.capture(q, x)))
            self._next = t + self.phase + self.period
        while t >= self._next - 1e-12:  # capture
            self._queue.append((self._next, self.capture(q, x)))
            self._next += self.period
        out = None
        lat = self.latency_frames * self.period
        if not self._started:  # the loop starts on a first frame: delivered at once
            self._started = True
            out = self._queue.popleft()
        while self._queue and self._queue[0][0] + lat <= t + 1e-12:
            out = self._queue.popleft()
        if out is None:
            return None, None, None
        return out[1], None, out[0]

    def describe(self) -> dict:
        """JSON-ready description for the run metadata (rates [Hz], latency [frames], noise [px])."""
        return {"kind": type(self).__name__, "rate_hz": 1.0 / self.period,
                "latency_frames": self.latency_frames, "noise_px": self.noise_px,
                "drop": self.drop, "seed": self.seed}


def run_servo(servo, plant, camera, duration: float, q0, dq0=None, *, t0: float = 0.0,
              sensor=None):
    """Drive ``plant`` with ``servo`` for ``duration`` [s] at its control period.

    Args:
        servo: a :class:`~visadapt.servo.ServoLoop` (not started; started here at ``t0``).
        plant: a :class:`~visadapt.simulation.Plant` of the servo's command kind.
        camera: the TRUE camera (truth for the log and for the sensor).
        q0 (nq,) [rad], dq0 (nv,) [rad/s]: the plant's start state.
        t0: the clock at the start [s] (any value: the loop runs on t - t0).
        sensor: :class:`TrueImage` (default) or a :class:`CameraFrames`-like sensor.

    Returns:
        the servo's :class:`~visadapt.simulation.SimulationResult` (true image logged;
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
