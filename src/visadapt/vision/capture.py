"""A live camera: OpenCV ``VideoCapture`` in a thread, capture times on a documented clock,
and a marker tracker with :class:`~visadapt.experiments.fake.FakeTracker`'s ``poll()``.

**Clocks.** :class:`VideoSource` stamps each frame with its capture time [s] on the CAMERA
clock: ``time.monotonic()`` when ``grab()`` returned, minus the camera's known ``latency``
[s] (exposure plus transfer, from its datasheet or a blinking-LED measurement), or, for a
file (``clock="file"``), the file's own timestamps (``CAP_PROP_POS_MSEC``) from ``t0``. The
servo loop wants capture times on the ROBOT's clock (the driver's ``read()`` time; franky's
runs at the robot's pace, not the wall clock's). :class:`ClockMap` aligns the two: feed it
``(robot time, monotonic time)`` pairs read together (one per control tick is plenty); it
fits ``t_robot = a + b t_mono`` over a sliding window (a rate ``b`` != 1 covers a robot clock
that runs slow, as franky-sim's does) and maps each capture time across.

**Threads.** The capture thread keeps only the newest frame (older ones are counted as
``dropped``: the loop wants the latest image, not a queue); :meth:`VideoSource.latest`
hands each frame over once. Detection runs in the caller's thread, in :meth:`MarkerTracker.poll`
(about 1 ms for a 640 x 480 frame): call it between control ticks or from a thread of its own.

**Half-covered markers.** With the camera's intrinsics (the detector's ``camera_matrix``, or
the tracker's own), the tracker applies the simulation's test
(:class:`~visadapt.vision.sensor.MarkerCamera`): a detection whose corners are not the image of
a square (:func:`~visadapt.vision.square.square_residual` above ``square_tolerance``, by default
:data:`~visadapt.vision.square.SQUARE_TOLERANCE_PX`) is a marker the arm half covers, decoded
with a corner pulled along the occluding edge; the frame is delivered missing (NaN) and counted
in ``lost`` and in ``rejected``. Without intrinsics there is no test (an uncalibrated camera's
wrong focal length alone moves a clean marker's residual past the tolerance).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque

import numpy as np

from ..errors import InputError
from .detect import MarkerDetector, load_cv2
from .sensor import diagonal_centre
from .square import SQUARE_TOLERANCE_PX, square_residual

__all__ = ["VideoSource", "MarkerTracker", "ClockMap"]


class VideoSource:
    """Frames from an OpenCV ``VideoCapture``, read in a background thread.

    Args:
        source: a device index (0: the first camera), a video file path, or a stream URL
            (``rtsp://...``, ``http://...``).
        clock: "monotonic" (``time.monotonic()`` at each grab, minus ``latency``) or "file"
            (the file's timestamps [s] plus ``t0``; for recorded videos and tests).
        latency: the camera's capture-to-grab latency [s] subtracted from each stamp.
        t0: the camera clock at a file's first frame [s] (``clock="file"``).
        realtime: a file is read at its frame rate (True) or as fast as possible (False).

    Raises:
        InputError: the source cannot be opened, or a bad argument.
    """

    def __init__(self, source, *, clock: str = "monotonic", latency: float = 0.0,
                 t0: float = 0.0, realtime: bool = False):
        if clock not in ("monotonic", "file"):
            raise InputError(f"capture clock {clock!r}: valid are 'monotonic', 'file'")
        if not (math.isfinite(latency) and latency >= 0):
            raise InputError(f"capture latency {latency!r}: a number of seconds >= 0")
        cv2 = load_cv2()
        self.source, self.clock, self.latency, self.t0 = source, clock, float(latency), float(t0)
        self._cap = cv2.VideoCapture(source)
        if not self._cap.isOpened():
            raise InputError(f"camera {source!r} cannot be opened (a device index, a video file "
                             "or a stream URL OpenCV can read)")
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps and fps > 0 else None
        self._pos = cv2.CAP_PROP_POS_MSEC
        self._delay = 1.0 / self.fps if (realtime and self.fps) else 0.0
        self._lock = threading.Lock()
        self._frame = None
        self.frames = self.dropped = 0
        self.ended = False
        self._running = True
        self._thread = threading.Thread(target=self._run, name="visadapt-capture", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        cap = self._cap
        while self._running:
            if not cap.grab():
                self.ended = True
                break
            t = time.monotonic() - self.latency
            if self.clock == "file":
                t = self.t0 + cap.get(self._pos) / 1000.0
            ok, img = cap.retrieve()
            if not ok:
                continue
            with self._lock:
                if self._frame is not None:
                    self.dropped += 1
                self._frame = (img, t, self.frames)
                self.frames += 1
            if self._delay:
                time.sleep(self._delay)

    def latest(self):
        """``(image, capture time [s] camera clock, index)`` of the newest frame not handed
        over yet, or None."""
        with self._lock:
            out, self._frame = self._frame, None
        return out

    def stop(self) -> None:
        """Stop the thread and release the device (idempotent)."""
        self._running = False
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._cap.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> bool:
        self.stop()
        return False


class ClockMap:
    """Camera (monotonic) time -> robot time, ``t_robot = a + b t_mono``, fitted over the
    last ``window`` pairs (module docstring). Until two pairs are in, ``b = 1``."""

    def __init__(self, window: int = 2000):
        self._pairs = deque()
        self.window = int(window)
        self._ref = None
        self._sums = np.zeros(5)  # n, sum m, sum r, sum m m, sum m r (relative to _ref)
        self.a, self.b = 0.0, 1.0

    def add(self, t_robot: float, t_mono: float | None = None) -> None:
        """One pair ``t_robot`` [s], ``t_mono`` [s] read together (``t_mono``: now by
        default); O(1)."""
        m = time.monotonic() if t_mono is None else float(t_mono)
        r = float(t_robot)
        if self._ref is None:
            self._ref = (r, m)
        dr, dm = r - self._ref[0], m - self._ref[1]
        self._pairs.append((dr, dm))
        self._sums += (1.0, dm, dr, dm * dm, dm * dr)
        if len(self._pairs) > self.window:
            odr, odm = self._pairs.popleft()
            self._sums -= (1.0, odm, odr, odm * odm, odm * odr)
        n, sm, sr, smm, smr = self._sums
        den = n * smm - sm * sm
        b = (n * smr - sm * sr) / den if n >= 2 and den > 1e-12 * max(n * smm, 1e-300) else 1.0
        a_rel = (sr - b * sm) / n
        self.b = float(b)
        self.a = float(self._ref[0] + a_rel - b * self._ref[1])

    def __call__(self, t_mono: float) -> float:
        """The robot time [s] of camera time ``t_mono`` [s]."""
        if not self._pairs:
            raise InputError("clock map: no (robot, camera) time pair yet (call add() first)")
        return self.a + self.b * float(t_mono)


class MarkerTracker:
    """A marker on the end effector, tracked in a :class:`VideoSource`'s frames.

    Args:
        source: the :class:`VideoSource`.
        detector: a :class:`~visadapt.vision.detect.MarkerDetector` (dictionary, sub-pixel
            corners, undistortion with the nominal intrinsics).
        marker_id: the tag's id.
        points: "centre" (one feature point: where the diagonals cross, the image of the
            square's centre under perspective; the model's single feature)
            or "corners" (four points, the detector's order; the model's features in it).
        clock: a :class:`ClockMap` (or any ``camera time -> robot time``); None: the
            capture times stay on the camera clock.
        camera_matrix: the calibrated intrinsics K (3, 3) [px] of the square test (None: the
            detector's, if it has them; neither: no test).
        square_tolerance: largest :func:`~visadapt.vision.square.square_residual` [px] of a
            delivered detection (0: no test).

    Attributes:
        lost: frames delivered missing (not found, or rejected); rejected: of them, found but
            not the image of a square.
    """

    def __init__(self, source: VideoSource, detector: MarkerDetector, marker_id: int = 0, *,
                 points: str = "centre", clock=None, camera_matrix=None,
                 square_tolerance: float = SQUARE_TOLERANCE_PX):
        if points not in ("centre", "corners"):
            raise InputError(f"marker points {points!r}: valid are 'centre', 'corners'")
        tol = float(square_tolerance) if isinstance(square_tolerance, int | float) else math.nan
        if not (math.isfinite(tol) and tol >= 0):
            raise InputError(f"square_tolerance must be a finite number >= 0 [px] (0: no test), "
                             f"got {square_tolerance!r}")
        K = detector.K if camera_matrix is None else np.asarray(camera_matrix, dtype=np.float64)
        if K is not None and (K.shape != (3, 3) or not np.isfinite(K).all()):
            raise InputError(f"camera_matrix must be a finite 3x3 intrinsic matrix, got shape {K.shape}")
        self.source, self.detector, self.marker_id = source, detector, int(marker_id)
        self.points, self.clock = points, clock
        self.camera_matrix, self.square_tolerance = K, tol
        self.size = 2 if points == "centre" else 8
        self.lost = self.rejected = 0

    def _square(self, corners) -> bool:
        """True when ``corners`` pass the square test (or there is none to apply)."""
        return (self.camera_matrix is None or self.square_tolerance == 0
                or square_residual(corners, self.camera_matrix) <= self.square_tolerance)

    def poll(self) -> tuple[np.ndarray | None, float | None]:
        """``(x [px] or None, capture time [s])``: the newest frame since the last poll
        (NaN where the marker was not found or failed the square test), or ``(None, None)``."""
        got = self.source.latest()
        if got is None:
            return None, None
        img, t_cap, _ = got
        corners = self.detector.find(img, self.marker_id)
        rejected = corners is not None and not self._square(corners)
        if corners is None or rejected:
            self.lost += 1
            self.rejected += int(rejected)
            x = np.full(self.size, np.nan)
        else:
            x = diagonal_centre(corners) if self.points == "centre" else corners.ravel()
        return x, (self.clock(t_cap) if self.clock is not None else t_cap)

    def wait(self, timeout: float = 5.0) -> tuple[np.ndarray, float]:
        """The first frame with the marker in it, square-tested (blocks at most ``timeout`` [s]).

        Raises:
            InputError: no frame with the marker within ``timeout``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            x, t = self.poll()
            if x is not None and np.isfinite(x).all():
                return x, t
            if x is None and self.source.ended:
                break
            time.sleep(0.002)
        raise InputError(f"tracker: no frame showing marker {self.marker_id} within "
                         f"{timeout:g} s (is it in view, is the dictionary right?)")
