"""Camera frames into the control loop: timestamps, image velocity, missing frames.

A camera (and its tracker) delivers image points at its own rate, asynchronously to the
control loop and late by its latency; sometimes it delivers nothing (the marker was not
found). :class:`FrameTracker` keeps the latest good frame and gives the controller, at every
control instant, an image position and velocity:

* **velocity** (when the tracker gives none): a first-order low-pass filter on the finite
  difference of consecutive good frames, over their capture timestamps,

  .. math::  \\dot x_f \\leftarrow \\dot x_f + (1 - e^{-\\Delta t/\\tau})
             \\Big(\\frac{x_k - x_{k-1}}{\\Delta t} - \\dot x_f\\Big)

  with ``Δt`` the time between the two captures and ``τ = velocity_filter`` [s] (0: the raw
  difference); zero until the second frame (the filter of
  :class:`visadapt.sim.SensorModel` with ``velocity="difference"``).
* **between frames**: ``"hold"`` keeps the latest frame (zero-order hold); ``"predict"``
  extrapolates it, ``x = x_k + dx_f (t - t_k)`` (this also makes up for the latency when the
  capture time is given).
* **missing frames** (a frame that is all or partly NaN) are counted and skipped; a frame
  captured before the latest good one (out of order) is skipped and counted too
  (``out_of_order``); one with the latest's capture time is the same frame again (skipped).
  While the latest good frame is older than ``stale_after`` [s], the measurement is *stale*:
  the loop pauses adaptation. A capture time that is not finite is an
  :class:`~visadapt.errors.InvalidTiming` (it would make every later frame look old).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError, InvalidTiming, ShapeError

__all__ = ["FrameTracker", "HOLD", "PREDICT", "check_capture_time"]

HOLD, PREDICT = "hold", "predict"
_F64 = np.dtype(float)


def check_capture_time(x_time, t: float, tolerance: float = 0.0) -> float:
    """A frame's capture time ``x_time`` [s] as a float, checked against the tick's time ``t``
    [s]: finite and not after ``t`` (by more than ``tolerance`` [s], the clocks' rounding).

    Raises:
        InvalidTiming: one line naming the value and what is valid.
    """
    try:
        t_cap = float(x_time)
    except (TypeError, ValueError):
        t_cap = math.nan
    if not (-math.inf < t_cap <= t + tolerance):  # (NaN fails too)
        raise InvalidTiming(f"a frame's capture time x_time = {x_time!r} s is not valid: it "
                            f"must be finite and at or before the tick's time t = {t!r} s")
    return t_cap


class FrameTracker:
    """The latest camera frame and the image velocity estimate.

    Args:
        size: 2N, the stacked image vector's length.
        velocity_filter: τ [s] of the velocity filter (>= 0).
        between_frames: ``"hold"`` or ``"predict"`` (module docstring).
        stale_after: age of the latest good frame [s] beyond which the measurement is stale.

    Attributes:
        frames: good frames received; missed: missing (NaN) frames; out_of_order: frames
            captured before the latest good one (skipped); stale_steps: control instants with
            a stale measurement.
    """

    def __init__(self, size: int, velocity_filter: float = 0.02, between_frames: str = HOLD,
                 stale_after: float = 0.25):
        if between_frames not in (HOLD, PREDICT):
            raise InputError(f"between_frames must be 'hold' or 'predict', got {between_frames!r}")
        tau = float(velocity_filter)
        if not (math.isfinite(tau) and tau >= 0):
            raise InputError(f"velocity_filter must be >= 0 s, got {velocity_filter!r}")
        stale = float(stale_after)
        if not stale > 0:
            raise InputError(f"stale_after must be > 0 s, got {stale_after!r}")
        self.size = size
        self._shape = (size,)
        self.tau = tau
        self.predict = between_frames == PREDICT
        self.stale_after = stale
        self.reset()

    def reset(self) -> None:
        """Forget every frame."""
        self.x = None
        self.time = -math.inf
        self._dt, self._a = None, 0.0
        self.dx = np.zeros(self.size)
        self.frames = 0
        self.missed = 0
        self.out_of_order = 0
        self.stale_steps = 0

    def frame(self, x, time: float, dx=None) -> bool:
        """Take a frame captured at ``time`` [s]: image points ``x`` (2N,) [px] (NaN: the
        tracker found nothing) and optionally the tracker's velocity ``dx`` (2N,) [px/s].

        Returns:
            whether the frame was new and good.

        Raises:
            ShapeError: a frame of the wrong size. InvalidTiming: ``time`` not finite.
        """
        if not (-math.inf < time < math.inf):  # (NaN fails too)
            raise InvalidTiming(f"a frame's capture time must be a finite number of seconds, "
                                f"got {time!r}")
        xa = x if (type(x) is np.ndarray and x.dtype == _F64) else np.asarray(x, dtype=float)
        if xa.shape != self._shape:
            raise ShapeError("x (measured image points)", (self.size,), xa.shape)
        if not math.isfinite(xa.dot(xa)):
            if not np.isfinite(xa).all():
                self.missed += 1
                return False
        if time <= self.time:  # the same frame again, or an older one (counted)
            if time < self.time:
                self.out_of_order += 1
            return False
        if dx is not None:
            self.dx = np.asarray(dx, dtype=float)
            if self.dx.shape != self._shape:
                raise ShapeError("dx (measured image velocity)", self._shape, self.dx.shape)
        elif self.x is not None:
            dt = time - self.time
            if dt != self._dt:  # the filter's weight for this frame interval (cached)
                self._dt = dt
                self._a = 1.0 if self.tau == 0 else 1.0 - math.exp(-dt / self.tau)
            self.dx = self.dx + self._a * ((xa - self.x) / dt - self.dx)
        self.x = xa.copy() if xa is x else xa
        self.time = float(time)
        self.frames += 1
        return True

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, bool]:
        """``(x [px], dx [px/s], fresh)`` for the controller at time ``t`` [s]; ``fresh`` is
        False (and counted) when the latest good frame is older than ``stale_after``."""
        age = t - self.time
        fresh = age <= self.stale_after
        if not fresh:
            self.stale_steps += 1
        if self.predict and age > 0.0:
            return self.x + age * self.dx, self.dx, fresh
        return self.x, self.dx, fresh
