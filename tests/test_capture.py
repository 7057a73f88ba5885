"""Live cameras: VideoSource on a video file the test renders, the marker tracker's poll(),
and the camera-to-robot clock map."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("cv2")

from visadapt.errors import InputError  # noqa: E402
from visadapt.vision.capture import ClockMap, MarkerTracker, VideoSource  # noqa: E402
from visadapt.vision.detect import MarkerDetector  # noqa: E402
from visadapt.vision.marker import Marker, render  # noqa: E402

FPS, N, W, H = 30.0, 24, 320, 240
BLANK = 12  # a frame without the marker (occluded)


def corners_at(i: int) -> np.ndarray:
    """The tag's true corners in frame ``i`` [px]: a 60 px square moving right and down."""
    c = np.array([100.0 + 3.1 * i, 90.0 + 1.7 * i])
    return c + np.array([[-30.0, -30.0], [30.0, -30.0], [30.0, 30.0], [-30.0, 30.0]])


def write_video(path: str, corners) -> str:
    """A lossless grey video at FPS of marker 7 warped onto each of ``corners`` [px] (None:
    a blank frame)."""
    import cv2

    marker = Marker(centre=np.zeros(3), e_u=np.array([1.0, 0, 0]), e_v=np.array([0, 1.0, 0]),
                    marker_id=7)
    out = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"FFV1"), FPS, (W, H), False)
    assert out.isOpened()
    for c in corners:
        out.write(np.full((H, W), 128, np.uint8) if c is None else render(marker, c, W, H))
    out.release()
    return path


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    return write_video(str(tmp_path_factory.mktemp("cam") / "marker.mkv"),
                       [None if i == BLANK else corners_at(i) for i in range(N)])


def test_a_video_file_is_tracked_with_capture_times_on_the_file_clock(video):
    with VideoSource(video, clock="file", t0=100.0, realtime=True) as src:
        tracker = MarkerTracker(src, MarkerDetector("4x4_50"), 7, points="corners")
        x0, t_first = tracker.wait()
        seen = {round((t_first - 100.0) * FPS): x0}
        while not src.ended or src.frames > len(seen) + src.dropped:
            x, t = tracker.poll()
            if x is not None:
                seen[round((t - 100.0) * FPS)] = x
            if src.ended and x is None:
                break
    assert src.frames == N and len(seen) >= N - src.dropped - 1 and len(seen) > N // 2
    for i, x in seen.items():
        if i == BLANK:
            assert np.isnan(x).all()
            assert tracker.lost == 1
        else:
            assert np.abs(x.reshape(4, 2) - corners_at(i)).max() < 0.5  # px, sub-pixel
    centre = MarkerTracker(VideoSource(video, clock="file"), MarkerDetector("4x4_50"), 7)
    xc, t = centre.wait()
    centre.source.stop()
    i = round(t * FPS)  # the newest frame when polled (the thread reads ahead)
    assert xc.shape == (2,) and t == pytest.approx(i / FPS, abs=1e-3) and i != BLANK
    assert np.allclose(xc, corners_at(i).mean(axis=0), atol=0.5)


def test_a_source_that_cannot_open_and_a_marker_never_seen_are_typed_errors(video, tmp_path):
    with pytest.raises(InputError, match="cannot be opened"):
        VideoSource(str(tmp_path / "nope.mkv"))
    with pytest.raises(InputError, match="valid are 'monotonic', 'file'"):
        VideoSource(video, clock="robot")
    with VideoSource(video, clock="file") as src, pytest.raises(InputError, match="marker 3"):
        MarkerTracker(src, MarkerDetector("4x4_50"), 3).wait(timeout=2.0)


def test_the_clock_map_fits_a_robot_clock_running_slow():
    cm = ClockMap(window=50)
    with pytest.raises(InputError, match="no \\(robot, camera\\) time pair"):
        cm(0.0)
    for k in range(200):  # the robot's clock runs at 0.9 of the wall's, offset by 1000 s
        m = 5.0 + 0.001 * k
        cm.add(1000.0 + 0.9 * (m - 5.0), m)
    assert cm.b == pytest.approx(0.9, rel=1e-6)
    assert cm(5.5) == pytest.approx(1000.45, abs=1e-6)


@pytest.mark.slow
def test_an_apriltag_on_the_arm_is_tracked_live_in_a_mujoco_rendered_video(tmp_path):
    """MuJoCo's offscreen renderer (``MUJOCO_GL=egl``) films an AprilTag 36h11 on the arm's
    tool while joint 1 turns; the video file is played through VideoSource at its frame rate
    and the tracker finds the tag's corners and centre where the camera projects them."""
    pytest.importorskip("mujoco")
    import time

    import cv2

    from visadapt import PinholeCamera, load_robot
    from visadapt.vision.scene import SceneRenderer, prepare_gl

    prepare_gl()
    robot = load_robot("paper_3dof")
    q0 = np.array([1.0, 0.8, -1.0])
    p0 = robot.feature_positions(q0)[0]
    cam = PinholeCamera.look_at(eye=p0 + [0.5, 0.2, 0.3], target=p0, fx=500, width=W,
                                height=H)
    marker = Marker.facing(robot, cam, q0, side=0.06, standoff=0.12,  # (clear of the tool ball)
                           dictionary="apriltag_36h11", marker_id=3)
    corners = robot.with_features(marker.corners())
    qs = [q0 + [0.003 * i, 0.0, 0.0] for i in range(8)]
    scene = SceneRenderer(robot, cam, marker, floor=False)
    path = str(tmp_path / "tag.mkv")
    out = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"FFV1"), FPS, (W, H), False)
    for q in qs:
        out.write(scene.render(q))
    out.release()
    scene.close()
    for points in ("corners", "centre"):
        seen = {}
        with VideoSource(path, clock="file", realtime=True) as src:
            tracker = MarkerTracker(src, MarkerDetector("apriltag_36h11"), 3, points=points)
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:
                x, t = tracker.poll()
                if x is not None:
                    seen[round(t * FPS)] = x
                elif src.ended:
                    break
                time.sleep(0.002)
        assert len(seen) >= 4 and tracker.lost == 0
        for i, x in seen.items():
            truth = cam.project(corners.feature_positions(qs[i]))
            if points == "centre":
                truth = cam.project(robot.with_features([marker.centre]).feature_positions(qs[i]))
            assert np.abs(np.reshape(x, (-1, 2)) - truth).max() < 1.0  # px


PULLED = (3, 5)  # frames whose bottom-right corner is pulled 7 px (an edge of the arm over it)
K_CAM = np.array([[300.0, 0.0, W / 2], [0.0, 300.0, H / 2], [0.0, 0.0, 1.0]])


class FrameList:
    """A :class:`VideoSource` stand-in handing over given frames, one per ``latest()``."""

    def __init__(self, images):
        self._frames = [(img, i / FPS, i) for i, img in enumerate(images)]
        self.ended = False

    def latest(self):
        if not self._frames:
            self.ended = True
            return None
        return self._frames.pop(0)


def _track(**kw):
    """Eight frames of the moving marker, PULLED ones with a corner off the square, through
    a corner tracker: ``([x per frame], tracker)``."""
    marker = Marker(centre=np.zeros(3), e_u=np.array([1.0, 0, 0]), e_v=np.array([0, 1.0, 0]),
                    marker_id=7)
    images = []
    for i in range(8):
        c = corners_at(i)
        if i in PULLED:
            c[2] += (6.0, 4.0)
        images.append(render(marker, c, W, H))
    tracker = MarkerTracker(FrameList(images), MarkerDetector("4x4_50"), 7, points="corners", **kw)
    return [tracker.poll()[0] for _ in images], tracker


def test_the_live_tracker_rejects_corners_that_are_not_the_image_of_a_square(video):
    """With the intrinsics, a marker decoded with one corner pulled off the square (residual
    2.9 px > 0.3 px) is delivered missing and counted (lost and rejected), as in simulation;
    clean frames pass. Without intrinsics there is no test."""
    seen, tracker = _track(camera_matrix=K_CAM)
    for i, x in enumerate(seen):
        assert np.isnan(x).all() == (i in PULLED), i
    assert tracker.rejected == tracker.lost == len(PULLED)
    seen, tracker = _track()  # the detector has no K: nothing to test with
    assert tracker.rejected == tracker.lost == 0 and all(np.isfinite(x).all() for x in seen)
    with VideoSource(video, clock="file") as src:
        with pytest.raises(InputError, match="square_tolerance"):
            MarkerTracker(src, MarkerDetector("4x4_50"), 7, square_tolerance=-1.0)
        with pytest.raises(InputError, match="camera_matrix"):
            MarkerTracker(src, MarkerDetector("4x4_50"), 7, camera_matrix=np.eye(2))
