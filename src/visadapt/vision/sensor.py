"""The camera of a simulated run: every frame rendered from the TRUE camera and detected.

:class:`MarkerCamera` is a :class:`~visadapt.runtime.frames.CameraFrames` (its own clock,
latency, seeded) whose :meth:`~MarkerCamera.capture` renders a frame at the arm's state and
detects the marker in it (:class:`~visadapt.vision.detect.MarkerDetector`). Two renderers:

* ``"tag"``: the tag alone warped onto a blank frame (:func:`~.marker.render`, fast; the arm
  is not drawn, nothing can hide the marker);
* ``"robot"``: the scene MuJoCo renders (:class:`~visadapt.vision.scene.SceneRenderer`: the
  arm's meshes, the marker, a floor), where the arm can hide the marker.

Two measurements (``features``): ``"centre"``, the marker's centre, the intersection of the
detected square's diagonals (the exact image of the centre under a pinhole projection, unlike
the corners' mean); ``"marker"``, the four corners in the detector's order (8,) [px], for a
robot whose feature points are the marker's corners (:meth:`~.marker.Marker.corners`).

A frame without the marker (not found, or hidden by the ``drop`` fraction) is missing: the
measurement is NaN and the loop predicts over it. So is a detection whose corners are not the
image of a square (:func:`~.square.square_residual` above ``square_tolerance``: a marker the
arm half covers, decoded with a corner pulled along the occluding edge; ``rejected``); the
first frame is always delivered (the loop starts on it). Missing frames are classified by truth:
``occluded`` when something of the scene lies between the camera and a corner (ray casts on
the true state, every frame, ``"robot"`` only), else lost for another reason (out of the image, edge-on, too small,
blurred). Every frame keeps the true projected corners, the detected ones (NaN when missing),
and the render and detection times (:meth:`MarkerCamera.frames`, :meth:`MarkerCamera.accuracy`).
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import InputError
from ..runtime.frames import CameraFrames
from .detect import MarkerDetector
from .marker import Marker, render
from .square import SQUARE_TOLERANCE_PX, square_residual

__all__ = ["MarkerCamera", "diagonal_centre", "RENDERERS", "MEASUREMENTS", "FRAME_STATES"]

RENDERERS = ("tag", "robot")
MEASUREMENTS = ("centre", "marker")
#: per-frame state codes: detected, not detected, hidden by the arm, hidden by ``drop``,
#: detected but not the image of a square (:func:`~.square.square_residual`)
FRAME_STATES = ("detected", "lost", "occluded", "dropped", "rejected")


def diagonal_centre(corners: np.ndarray) -> np.ndarray:
    """Intersection (2,) [px] of the diagonals TL-BR and TR-BL of ``corners`` (4, 2)."""
    p, r = corners[0], corners[2] - corners[0]
    q, s = corners[1], corners[3] - corners[1]
    cross = r[0] * s[1] - r[1] * s[0]
    t = ((q[0] - p[0]) * s[1] - (q[1] - p[1]) * s[0]) / cross
    return p + t * r


def _stats(a) -> dict | None:
    a = np.asarray(a, dtype=float).ravel()
    a = a[np.isfinite(a)]
    if not a.size:
        return None
    return {"mean": float(a.mean()), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


class MarkerCamera(CameraFrames):
    """A simulated camera that renders the end-effector marker and detects it (module docstring).

    Args:
        robot: the true robot: one feature point at the marker's centre (``features="centre"``)
            or its four corners (``"marker"``).
        camera: the TRUE camera (with ``width`` and ``height``).
        marker: the :class:`~.marker.Marker` (or a configuration ``q`` [rad] at which a marker
            of side ``side`` centred on the feature point faces the camera squarely).
        side: the marker's black square [m] (only when ``marker`` is a configuration).
        rate [Hz], latency_frames: the camera. noise: Gaussian image noise [grey levels].
        drop: fraction of frames in which the marker is hidden (never the first); seed.
        refine: the detector's corner refinement; render: "tag" or "robot";
        features: "centre" or "marker"; supersample: the tag warp's anti-aliasing;
        scene: keyword arguments of :class:`~visadapt.vision.scene.SceneRenderer`
            (``exposure_noise``, ``exposure`` [s], ``shadows``, ``floor``).
        on_frame: called with every rendered frame (H, W) uint8 (e.g. a video writer).
        square_tolerance: largest :func:`~.square.square_residual` [px] of a delivered
            detection (with the camera's K; 0: no test).
    """

    def __init__(self, robot, camera, marker, side: float = 0.08, rate: float = 30.0,
                 latency_frames: int = 1, noise: float = 0.0, drop: float = 0.0, seed: int = 0,
                 refine: str = "subpix", render: str = "tag", features: str = "centre",
                 supersample: int = 2, scene: dict | None = None, on_frame=None,
                 square_tolerance: float = SQUARE_TOLERANCE_PX):
        self.scene = None
        super().__init__(rate, latency_frames, drop=drop, seed=seed)
        if render not in RENDERERS:
            raise InputError(f"unknown renderer {render!r}; valid: {', '.join(RENDERERS)}")
        if features not in MEASUREMENTS:
            raise InputError(f"unknown marker measurement {features!r}; valid: "
                             f"{', '.join(MEASUREMENTS)}")
        self.robot, self.camera = robot, camera
        if not isinstance(marker, Marker):
            marker = Marker.facing(robot, camera, marker, side)
        self.marker, self.render_kind, self.features = marker, render, features
        self.n_out = 4 if features == "marker" else 1
        if robot.n_features != self.n_out:
            raise InputError(f"features={features!r} needs a robot with {self.n_out} feature "
                             f"point(s) (the marker's {'corners' if self.n_out == 4 else 'centre'})"
                             f", it has {robot.n_features}")
        self.corner_robot = robot.with_features(marker.corners())
        self._data = robot.model.createData()
        self.detector = MarkerDetector(marker.dictionary, refine)
        self.noise, self.supersample = float(noise), int(supersample)
        self.width, self.height = int(camera.width), int(camera.height)
        if render == "robot":
            from .scene import SceneRenderer

            self.scene = SceneRenderer(robot, camera, marker, seed=seed, pixel_noise=noise,
                                       **(scene or {}))
            self.scene.reset()
        self.on_frame = on_frame
        self.square_tolerance = float(square_tolerance)
        if not (np.isfinite(self.square_tolerance) and self.square_tolerance >= 0):
            raise InputError(f"square_tolerance must be a finite number >= 0 [px] (0: no test), "
                             f"got {square_tolerance!r}")
        self._dq = None

    def reset(self) -> None:
        """Restart the clock, the noise and the records."""
        super().reset()
        if self.scene is not None:
            self.scene.reset()
        self._truth, self._found, self._times, self._state = [], [], [], []
        self._covered = []

    def __call__(self, t, q, dq, x, dx):
        """As :meth:`CameraFrames.__call__` (the joint velocity kept for motion blur)."""
        self._dq = dq
        return super().__call__(t, q, dq, x, dx)

    def _frame(self, q, truth) -> np.ndarray:
        """Render the frame at ``q`` whose marker corners project to ``truth`` (4, 2)."""
        if self.scene is None:
            return render(self.marker, truth, self.width, self.height, self.supersample,
                          noise=self.noise, rng=self.rng)
        blur = 0.0
        if self.scene.exposure > 0 and self._dq is not None:  # the corners' image motion
            ahead = self.corner_robot.feature_positions(self.robot.configuration(
                self.robot.angles(q) + self.scene.exposure * np.asarray(self._dq)), self._data)
            moved = self.camera.project(ahead, check=False)
            blur = float(np.nanmax(np.linalg.norm(moved - truth, axis=1)))
        return self.scene.render(q, self._dq, blur)

    def capture(self, q, x_true) -> np.ndarray:
        """Render the frame at ``q`` and detect the marker: its centre (2,) or corners (8,)
        [px], NaN when it is missing."""
        missing = np.full(2 * self.n_out, np.nan)
        world = self.corner_robot.feature_positions(q, self._data)
        truth = self.camera.project(world, check=False)
        if self.camera.depth(world).min() <= 0:
            truth[:] = np.nan  # behind the camera: no image
        first = not self._queue_started
        dropped = self.drop and not first and self.rng.random() < self.drop
        self._queue_started = True
        self._truth.append(truth)
        self._covered.append(False)
        if dropped:
            self._record(None, (np.nan, np.nan), "dropped")
            return missing
        t0 = time.perf_counter()
        frame = self._frame(q, truth)
        t1 = time.perf_counter()
        corners = self.detector.find(frame, self.marker.marker_id)
        times = (1e3 * (t1 - t0), 1e3 * (time.perf_counter() - t1))
        if self.on_frame is not None:
            self.on_frame(frame)
        covered = (self.scene is not None and bool(np.isfinite(truth).all())
                   and self.scene.hidden(q, world))
        self._covered[-1] = covered
        if corners is None:
            self._record(None, times, "occluded" if covered else "lost")
            return missing
        if (self.square_tolerance > 0 and not first
                and square_residual(corners, self.camera.K) > self.square_tolerance):
            self._record(corners, times, "rejected")  # kept in the record, not delivered
            return missing
        self._record(corners, times, "detected")
        if self.features == "marker":
            return corners.ravel().copy()
        return diagonal_centre(corners)

    def _record(self, corners, times, state: str) -> None:
        self._found.append(np.full((4, 2), np.nan) if corners is None else corners)
        self._times.append(times)
        self._state.append(FRAME_STATES.index(state))

    def frames(self) -> dict:
        """Per frame (in capture order): ``truth`` and ``detected`` corners (F, 4, 2) [px]
        (NaN: not found; a ``rejected`` frame keeps the corners found, not delivered),
        ``render_ms`` and ``detect_ms`` (F,) (NaN: not rendered), ``state`` (F,) int (an
        index of :data:`FRAME_STATES`), ``covered`` (F,) bool: something of the scene between
        the camera and a corner (``"robot"``; ray casts on the true state)."""
        times = np.asarray(self._times, dtype=float).reshape(-1, 2)
        return {"truth": np.asarray(self._truth, float).reshape(-1, 4, 2),
                "detected": np.asarray(self._found, float).reshape(-1, 4, 2),
                "render_ms": times[:, 0], "detect_ms": times[:, 1],
                "state": np.asarray(self._state, dtype=np.int8),
                "covered": np.asarray(self._covered, dtype=bool)}

    def accuracy(self) -> dict:
        """The run's detector accuracy against the true projection [px]: corner error over all
        corners and per corner (mean, p95, max), centre error; frames captured, lost (every
        missing frame), occluded (not found and covered by the arm), hidden (the ``drop``
        fraction), rejected (found, not the image of a square), covered (the arm between the
        camera and a corner) and of them found; render
        and detection times per frame [ms] (median, p95, max)."""
        f = self.frames()
        ok = f["state"] == 0
        err = np.linalg.norm(f["detected"] - f["truth"], axis=2)  # (F, 4), NaN when missing
        err[~ok] = np.nan  # (a rejected detection is kept in the record, not delivered)
        centre_err = [np.linalg.norm(diagonal_centre(d) - diagonal_centre(t))
                      for d, t in zip(f["detected"][ok], f["truth"][ok], strict=True)]

        def timing(a):
            a = a[np.isfinite(a)]
            return None if not a.size else {"median": float(np.median(a)),
                                             "p95": float(np.percentile(a, 95)),
                                             "max": float(a.max())}

        side = np.linalg.norm(np.roll(f["truth"], -1, axis=1) - f["truth"], axis=2).mean(axis=1)
        counts = np.bincount(f["state"], minlength=len(FRAME_STATES))
        return {"detector": self.marker.dictionary, "render": self.render_kind,
                "features": self.features, "frames": int(f["state"].size),
                "lost": int(counts[1:].sum()), "occluded": int(counts[2]),
                "hidden": int(counts[3]), "rejected": int(counts[4]),
                "covered": int(f["covered"].sum()),
                "covered_but_detected": int((f["covered"] & ok).sum()),
                "corner_error_px": _stats(err),
                "per_corner_error_px": [_stats(err[:, i]) for i in range(4)],
                "centre_error_px": _stats(centre_err),
                "render_ms": timing(f["render_ms"]), "detect_ms": timing(f["detect_ms"]),
                "marker_side_m": self.marker.side,
                "marker_side_px_first_frame": float(side[0]) if side.size else None}

    def describe(self) -> dict:
        """JSON-ready description for the run metadata (rate [Hz], latency [frames], noise
        [grey levels], renderer, measurement, marker side [m])."""
        out = super().describe()
        out.update(kind=f"rendered {self.marker.dictionary} marker ({self.render_kind})",
                   image_noise=self.noise, supersample=self.supersample,
                   features=self.features, marker_side_m=self.marker.side)
        return out

    def close(self) -> None:
        """Free the renderer's offscreen context (``"robot"``)."""
        if self.scene is not None:
            self.scene.close()
