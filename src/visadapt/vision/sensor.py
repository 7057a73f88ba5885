"""Detecting the marker, and the camera of a simulated run that renders and detects it.

The frames are detected by :class:`~visadapt.vision.detect.MarkerDetector`; the marker's
centre is the intersection of the detected square's diagonals (the exact image of the centre
under a pinhole projection, unlike the corners' mean). :class:`MarkerCamera` is a
:class:`~visadapt.runtime.frames.CameraFrames` whose frames are rendered (:func:`~.marker.render`, TRUE
camera) and detected; it keeps every frame's corner and centre error against the true
projection, and the render and detection times (:meth:`MarkerCamera.accuracy`).
"""

from __future__ import annotations

import time

import numpy as np

from ..runtime.frames import CameraFrames
from .detect import MarkerDetector
from .marker import Marker, render

__all__ = ["MarkerCamera", "diagonal_centre"]


def diagonal_centre(corners: np.ndarray) -> np.ndarray:
    """Intersection (2,) [px] of the diagonals TL-BR and TR-BL of ``corners`` (4, 2)."""
    p, r = corners[0], corners[2] - corners[0]
    q, s = corners[1], corners[3] - corners[1]
    cross = r[0] * s[1] - r[1] * s[0]
    t = ((q[0] - p[0]) * s[1] - (q[1] - p[1]) * s[0]) / cross
    return p + t * r


class MarkerCamera(CameraFrames):
    """A simulated camera that renders the end-effector marker and detects it.

    Args:
        robot: the true robot (one feature point: the marker's centre).
        camera: the TRUE camera (with ``width`` and ``height``).
        q_mount: the configuration at which the marker faces the camera squarely.
        side: the marker's black square [m]; rate [Hz], latency_frames: the camera.
        noise: Gaussian image noise [grey levels]; supersample: render anti-aliasing.
        drop: fraction of frames in which the marker is hidden (an occlusion: the frame is
            not rendered and counts as lost; never the first); seed: noise and drop seed.
        refine, dictionary: the detector's corner refinement and the marker's dictionary
            (:mod:`~visadapt.vision.detect`).
    """

    def __init__(self, robot, camera, q_mount, side: float = 0.08, rate: float = 30.0,
                 latency_frames: int = 1, noise: float = 0.0, supersample: int = 2,
                 drop: float = 0.0, seed: int = 0, refine: str = "subpix",
                 dictionary: str = "4x4_50"):
        super().__init__(rate, latency_frames, drop=drop, seed=seed)
        self.robot, self.camera = robot, camera
        self.marker = Marker.facing(robot, camera, q_mount, side, dictionary=dictionary)
        self.corner_robot = robot.with_features(self.marker.corners())
        self._data = robot.model.createData()
        self.detector = MarkerDetector(self.marker.dictionary, refine)
        self.noise, self.supersample = float(noise), int(supersample)
        self.width, self.height = int(camera.width), int(camera.height)

    def reset(self) -> None:
        """Restart the clock, the noise and the statistics."""
        super().reset()
        self.corner_errors, self.centre_errors, self.times_ms, self.lost = [], [], [], 0
        self.side_px = None  # the marker's mean side in the first detected frame [px]
        self.hidden = 0

    def capture(self, q, x_true) -> np.ndarray:
        """Render the frame at ``q``, detect the marker; its centre (2,) [px] or NaN."""
        hidden = self.drop and self._queue_started and self.rng.random() < self.drop
        self._queue_started = True
        if hidden:
            self.lost += 1
            self.hidden += 1
            return np.full(2, np.nan)
        truth = self.camera.project(self.corner_robot.feature_positions(q, self._data),
                                    check=False)
        t0 = time.perf_counter()
        frame = render(self.marker, truth, self.width, self.height, self.supersample,
                       noise=self.noise, rng=self.rng)
        t1 = time.perf_counter()
        corners = self.detector.find(frame, self.marker.marker_id)
        self.times_ms.append((1e3 * (t1 - t0), 1e3 * (time.perf_counter() - t1)))
        if corners is None:
            self.lost += 1
            return np.full(2, np.nan)
        if self.side_px is None:
            self.side_px = float(np.linalg.norm(np.roll(truth, -1, axis=0) - truth, axis=1).mean())
        centre = diagonal_centre(corners)
        self.corner_errors.append(np.linalg.norm(corners - truth, axis=1))
        self.centre_errors.append(float(np.linalg.norm(centre - np.asarray(x_true)[:2])))
        return centre

    def accuracy(self) -> dict:
        """The detector's measured accuracy over the run's frames: corner and centre errors
        against the true projection [px] (mean, p95, max); frames captured, lost (hidden or
        not detected) and hidden; median render and detection times [ms]."""
        def stats(a):
            a = np.asarray(a, dtype=float).ravel()
            if not a.size:
                return None
            return {"mean": float(a.mean()), "p95": float(np.percentile(a, 95)),
                    "max": float(a.max())}

        times = np.asarray(self.times_ms).reshape(-1, 2)
        return {"detector": self.marker.dictionary, "frames": len(times) + self.hidden,
                "lost": self.lost, "hidden": self.hidden, "corner_error_px": stats(self.corner_errors),
                "centre_error_px": stats(self.centre_errors),
                "render_ms": float(np.median(times[:, 0])) if times.size else None,
                "detect_ms": float(np.median(times[:, 1])) if times.size else None,
                "marker_side_m": self.marker.side, "marker_side_px_first_frame": self.side_px}

    def describe(self) -> dict:
        """JSON-ready description for the run metadata (rate [Hz], latency [frames], noise [px], marker side [m])."""
        out = super().describe()
        out.update(kind="rendered ArUco marker", image_noise=self.noise,
                   supersample=self.supersample)
        return out
