"""The camera frames a closed loop is fed, as the loop reads them: ``reset()``, ``sensor(t, q,
dq, x_true, dx_true) -> (x or None, dx or None, capture time)`` and ``describe()``.

:class:`TrueImage` is the ideal sensor (the true image at every control instant);
:class:`CameraFrames` a camera on its own clock, late, noisy and losing frames, seeded. A
rendered camera (:class:`visadapt.vision.MarkerCamera`) is a :class:`CameraFrames` whose
:meth:`~CameraFrames.capture` renders and detects. :func:`visadapt.servo.run_servo` and
:class:`visadapt.experiments.fake.FakeTracker` read them.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from ..errors import InputError, InvalidTiming

__all__ = ["TrueImage", "CameraFrames"]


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
