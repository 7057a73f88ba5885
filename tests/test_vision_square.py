"""The square test of marker detections: the corners of a marker are the image of a square;
a detection the arm half covers (a corner pulled along the occluding edge) is not, and the
camera delivers it as missing (``rejected``)."""

from __future__ import annotations

import functools

import numpy as np
import pytest

pytest.importorskip("cv2")

from visadapt import load_robot  # noqa: E402
from visadapt.camera import PinholeCamera  # noqa: E402
from visadapt.errors import InputError  # noqa: E402
from visadapt.experiments.scenarios.generic import arm_scenario  # noqa: E402
from visadapt.vision import MarkerCamera  # noqa: E402
from visadapt.vision.square import SQUARE_TOLERANCE_PX, square_residual  # noqa: E402


def _corners(camera, centre, tilt, side=0.08):
    """The image (4, 2) [px] of a square of ``side`` [m] at ``centre``, turned by ``tilt``
    [rad] about its x and y axes, corners in the detector's order."""
    cx, sx, cy, sy = np.cos(tilt[0]), np.sin(tilt[0]), np.cos(tilt[1]), np.sin(tilt[1])
    R = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]]) @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    square = side * np.array([[-0.5, 0.5, 0], [0.5, 0.5, 0], [0.5, -0.5, 0], [-0.5, -0.5, 0]])
    camera_frame = np.asarray(centre) + square @ R.T  # the camera looks along +z
    uv = camera_frame[:, :2] / camera_frame[:, 2:]
    return np.column_stack([camera.fx * uv[:, 0] + camera.u0, camera.fy * uv[:, 1] + camera.v0])


CAMERA = PinholeCamera(fx=800.0, fy=800.0, u0=319.5, v0=239.5)


def test_a_square_seen_obliquely_passes_and_a_pulled_corner_fails():
    rng = np.random.default_rng(0)
    for _ in range(10):
        c = _corners(CAMERA, [rng.uniform(-0.2, 0.2), rng.uniform(-0.1, 0.1), rng.uniform(0.5, 1.2)],
                     rng.uniform(-0.8, 0.8, 2))
        assert square_residual(c, CAMERA.K) < 1e-6
        # noise of a good detection stays well inside the tolerance
        assert square_residual(c + rng.normal(0, 0.05, c.shape), CAMERA.K) < 0.5 * SQUARE_TOLERANCE_PX
        # a focal length 5 % off (a rough calibration): still inside
        wrong = np.diag([1.05, 1.05, 1.0]) @ CAMERA.K
        wrong[:2, 2] = CAMERA.K[:2, 2]
        assert square_residual(c, wrong) < SQUARE_TOLERANCE_PX
        # one corner pulled 4 px along an edge (the forearm covering it): rejected
        pulled = c.copy()
        edge = (c[1] - c[0]) / np.linalg.norm(c[1] - c[0])
        pulled[1] -= 4.0 * edge
        assert square_residual(pulled, CAMERA.K) > SQUARE_TOLERANCE_PX
    assert square_residual(np.full((4, 2), np.nan), CAMERA.K) == np.inf


@functools.cache
def panda():
    robot = load_robot("panda", features=[[0.0, 0.0, 0.1]])
    return robot, arm_scenario(robot, duration=1.0)


def test_the_camera_delivers_a_detection_that_is_not_a_square_as_missing():
    robot, sc = panda()
    cam = MarkerCamera(robot, sc.camera, sc.q0, side=0.08, latency_frames=0)
    cam.reset()
    x = sc.camera.project(robot.feature_positions(sc.q0)).ravel()
    found = cam.detector.find

    def pulled(frame, marker_id=None):  # a detector that pulls one corner 5 px
        c = found(frame, marker_id)
        return None if c is None else c + np.array([[0.0, 0.0], [-5.0, 0.0], [0.0, 0.0], [0.0, 0.0]])

    assert np.isfinite(cam.capture(sc.q0, x)).all()
    cam.detector.find = pulled
    assert np.isnan(cam.capture(sc.q0, x)).all()  # rejected: missing
    cam.detector.find = found
    assert np.isfinite(cam.capture(sc.q0, x)).all()
    acc, frames = cam.accuracy(), cam.frames()
    assert acc["lost"] == acc["rejected"] == 1 and acc["occluded"] == 0
    assert frames["state"].tolist() == [0, 4, 0] and np.isfinite(frames["detected"][1]).all()
    assert acc["corner_error_px"]["max"] < 1.0  # over the delivered frames only
    for tolerance in (SQUARE_TOLERANCE_PX, 0.0):  # the first frame always; 0: no test
        other = MarkerCamera(robot, sc.camera, sc.q0, side=0.08, latency_frames=0,
                             square_tolerance=tolerance)
        other.reset()
        other.detector.find = pulled
        assert np.isfinite(other.capture(sc.q0, x)).all()  # the loop starts on it
        assert np.isfinite(other.capture(sc.q0, x)).all() == (tolerance == 0.0)
    with pytest.raises(InputError, match="square_tolerance"):
        MarkerCamera(robot, sc.camera, sc.q0, square_tolerance=-1.0)
