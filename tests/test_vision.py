"""Vision in the loop: a rendered ArUco marker on the end effector, detected by OpenCV."""

from __future__ import annotations

import functools

import numpy as np
import pytest

pytest.importorskip("cv2")

from visadapt import load_robot  # noqa: E402
from visadapt.cli.main import main  # noqa: E402
from visadapt.errors import InputError  # noqa: E402
from visadapt.experiments.scenarios.generic import arm_scenario  # noqa: E402
from visadapt.experiments.servo_runs import run_scenario  # noqa: E402
from visadapt.vision import Marker, MarkerCamera, MarkerDetector, render  # noqa: E402
from visadapt.vision.marker import degenerate, homography  # noqa: E402
from visadapt.vision.sensor import diagonal_centre  # noqa: E402


@functools.cache
def panda():
    robot = load_robot("panda", features=[[0.0, 0.0, 0.1]])
    return robot, arm_scenario(robot, duration=20.0)


def test_homography_maps_the_four_points_and_the_diagonal_centre_is_projective():
    src = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    dst = np.array([[100.0, 50.0], [160.0, 55.0], [150.0, 120.0], [95.0, 110.0]])
    H = homography(src, dst)
    h = np.c_[src, np.ones(4)] @ H.T
    assert np.allclose(h[:, :2] / h[:, 2:], dst, atol=1e-9)
    c = H @ [5.0, 5.0, 1.0]
    assert np.allclose(diagonal_centre(dst), c[:2] / c[2], atol=1e-9)


def test_a_degenerate_quadrilateral_has_no_homography_and_renders_no_tag():
    """Three corners collinear (a marker seen edge-on: an exactly singular 8 x 8 system),
    a point repeated or not finite: no homography, the frame is the background, no exception."""
    square = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    edge_on = np.array([[100.0, 50.0], [160.0, 50.0], [220.0, 50.0], [95.0, 110.0]])
    line = np.array([[100.0, 50.0], [120.0, 60.0], [140.0, 70.0], [160.0, 80.0]])
    repeated = np.array([[100.0, 50.0], [100.0, 50.0], [150.0, 120.0], [95.0, 110.0]])
    assert not degenerate(square)
    for dst in (edge_on, line, repeated, np.full((4, 2), np.nan)):
        assert degenerate(dst) and homography(square, dst) is None
        assert homography(dst, square) is None
    marker = Marker(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 0.08)
    frame = render(marker, line, 320, 240, background=77)
    assert frame.shape == (240, 320) and (frame == 77).all()


def test_marker_faces_the_camera_and_is_detected_to_subpixel_accuracy():
    robot, sc = panda()
    cam = MarkerCamera(robot, sc.camera, sc.q0, side=0.08, latency_frames=0)
    cam.reset()
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = robot.configuration(robot.angles(sc.q0) + 0.05 * rng.standard_normal(robot.nv))
        x = sc.camera.project(robot.feature_positions(q)).ravel()
        centre = cam.capture(q, x)
        assert np.isfinite(centre).all()
    acc = cam.accuracy()
    assert acc["lost"] == 0 and acc["frames"] == 20
    assert acc["corner_error_px"]["mean"] < 0.4 and acc["corner_error_px"]["max"] < 1.0
    assert acc["centre_error_px"]["mean"] < 0.25 and acc["centre_error_px"]["max"] < 0.6


def test_a_marker_outside_the_frame_is_lost_and_counted():
    robot, sc = panda()
    marker = Marker(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 0.08)
    frame = render(marker, np.array([[-200.0, -200], [-150, -200], [-150, -150], [-200, -150]]),
                   640, 480)
    assert frame.shape == (480, 640) and MarkerDetector().find(frame) is None
    cam = MarkerCamera(robot, sc.camera, sc.q0)
    cam.reset()
    q_away = robot.configuration(robot.angles(sc.q0) + np.r_[2.5, np.zeros(robot.nv - 1)])
    assert np.isnan(cam.capture(q_away, np.zeros(2))).all()
    assert cam.accuracy()["lost"] == 1 and cam.accuracy()["occluded"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["inverse-jacobian", "transpose-jacobian", "kinematic"])
def test_panda_converges_through_the_detector_at_30_hz_with_one_frame_latency(kind):
    _, sc = panda()
    res = run_scenario(sc.with_(duration=10.0), kind, vision="aruco", camera_hz=30.0, latency_frames=1)
    assert res.status == "ok", res.status
    assert res.summary()["rms_error_last_5s_px"] < 1.5  # truth: the true projection
    acc = res.metadata["vision"]
    assert acc["frames"] == 301 and acc["centre_error_px"]["mean"] < 0.25
    assert np.any(res.x_meas != res.x)  # the loop saw the detector, not the truth


def test_vision_needs_one_feature_point_and_cli_flags_are_checked(tmp_path):
    robot3 = load_robot("panda", features=[[0, 0, 0.1], [0.1, 0, 0.05]])
    with pytest.raises(InputError, match="centre: one feature point"):
        run_scenario(arm_scenario(robot3, duration=1.0), "kinematic", vision="aruco")
    rc = main(["run", "--robot", "panda", "--vision", "aruco", "--noise-px", "1",
               "--out", str(tmp_path), "--quiet", "--no-plots"])
    assert rc == 2


def test_cli_vision_run(tmp_path, capsys):
    rc = main(["run", "--robot", "panda", "--vision", "aruco", "--camera-hz", "30",
               "--latency-frames", "1", "--controller", "kinematic", "--duration", "1",
               "--quiet", "--no-plots", "--out", str(tmp_path)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "detector on 31 frames (0 lost, 0 occluded)" in out and (tmp_path / "kinematic" / "result.npz").exists()


def test_cli_vision_on_the_mujoco_plant(tmp_path):
    pytest.importorskip("mujoco")
    rc = main(["run", "--robot", "panda", "--plant", "mujoco", "--vision", "aruco",
               "--controller", "inverse-jacobian", "--duration", "0.5", "--quiet", "--no-plots",
               "--out", str(tmp_path)])
    assert rc == 0
    summary = (tmp_path / "inverse-jacobian" / "summary.json").read_text()
    assert '"status": "ok"' in summary


def test_hidden_frames_are_lost_counted_and_the_loop_holds(tmp_path):
    _, sc = panda()
    res = run_scenario(sc.with_(duration=2.0), "kinematic", vision="aruco", drop=0.3, seed=3)
    acc, meta = res.metadata["vision"], res.metadata
    assert res.status == "ok" and acc["frames"] == 61
    assert 0.15 * 61 < acc["hidden"] < 0.45 * 61 and acc["lost"] == acc["hidden"]
    # the loop counts the lost frames delivered by the end (one frame of latency)
    assert acc["lost"] - 1 <= meta["missed_frames"] <= acc["lost"]
    assert res.summary()["final_error_px"] < 2.0


def test_apriltag_marker_corners_as_features_through_the_tag_warp():
    """`features="marker"`: the four corners are the measurement (8,), in the detector's order,
    for AprilTag 36h11 too; the scenario's feature points are the marker's corners."""
    from visadapt.experiments.servo_runs import marker_scenario
    from visadapt.vision import VisionSettings

    robot, sc = panda()
    settings = VisionSettings(detector="apriltag", features="marker", latency_frames=0)
    sc4, marker = marker_scenario(sc.with_(duration=1.0), settings)
    assert sc4.robot.n_features == 4 and np.allclose(sc4.robot.features, marker.corners())
    assert marker.dictionary == "apriltag_36h11" and marker.cells == 8
    cam = MarkerCamera(sc4.robot, sc4.camera, marker, features="marker", latency_frames=0)
    cam.reset()
    x = sc4.camera.project(sc4.robot.feature_positions(sc4.q0)).ravel()
    meas = cam.capture(sc4.q0, x)
    assert meas.shape == (8,) and np.abs(meas - x).max() < 0.6
    frames = cam.frames()
    assert frames["truth"].shape == (1, 4, 2) and np.allclose(frames["truth"].ravel(), x)
    with pytest.raises(InputError, match="track the marker's 4 corners.*marker_scenario"):
        run_scenario(sc.with_(duration=0.1), "kinematic", vision=settings)
    with pytest.raises(InputError, match="moves the feature points"):
        run_scenario(sc.with_(duration=0.1), "kinematic", vision="aruco", render="robot")


def test_scenario_file_vision_table(tmp_path):
    from visadapt.errors import ScenarioError
    from visadapt.experiments.scenarios.config import load_scenario_file

    sc, opts = load_scenario_file("examples/ur5_occlusion.toml")
    v, marker = opts["vision"], opts["marker"]
    assert v.render == "robot" and v.features == "marker" and v.camera_hz == 30.0
    assert sc.robot.n_features == 4 and np.allclose(sc.robot.features, marker.corners())
    bad = tmp_path / "bad.toml"
    bad.write_text('[robot]\nname = "ur5"\n[vision]\nrender = "photo"\n')
    with pytest.raises(ScenarioError, match="vision.*photo.*tag, robot"):
        load_scenario_file(str(bad))
    bad.write_text('[robot]\nname = "ur5"\n[vision]\ndictionary = "9x9_1"\n')
    with pytest.raises(ScenarioError, match="unknown marker dictionary"):
        load_scenario_file(str(bad))


@pytest.mark.slow
def test_cli_rendered_scene_with_marker_corners_writes_frames_and_video(tmp_path, capsys):
    """`--render robot --features marker --video`: the arm drawn by MuJoCo, four corners as
    features; the summary counts lost and occluded frames, vision_frames.npz holds the truth
    beside the detector's corners, the clip has every frame."""
    cv2 = pytest.importorskip("cv2")
    pytest.importorskip("mujoco")
    video = tmp_path / "clip.mp4"
    rc = main(["run", "--robot", "panda", "--vision", "aruco", "--render", "robot",
               "--features", "marker", "--camera-hz", "30", "--latency-frames", "1",
               "--controller", "kinematic", "--duration", "1", "--quiet", "--no-plots",
               "--out", str(tmp_path / "out"), "--video", str(video)])
    assert rc == 0
    assert "detector on 31 frames (0 lost, 0 occluded)" in capsys.readouterr().out
    import json

    folder = tmp_path / "out" / "kinematic"
    s = json.loads((folder / "summary.json").read_text())
    assert s["lost_frames"] == 0 and s["occluded_frames"] == 0
    assert s["detector_corner_error_px"]["max"] < 1.0 and s["render_ms_per_frame"]["median"] > 0
    f = np.load(folder / "vision_frames.npz")
    assert f["truth"].shape == f["detected"].shape == (31, 4, 2) and (f["state"] == 0).all()
    assert np.linalg.norm(f["detected"] - f["truth"], axis=2).max() < 1.0
    cap = cv2.VideoCapture(str(video))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 31


def test_cli_vision_flags_need_vision(tmp_path):
    for extra in (["--render", "robot"], ["--features", "marker"], ["--video", "x.mp4"]):
        rc = main(["run", "--robot", "panda", "--duration", "0.1", "--quiet", "--no-plots",
                   "--out", str(tmp_path), *extra])
        assert rc == 2, extra


@pytest.mark.slow
def test_the_laws_ride_through_the_forearm_covering_the_marker():
    """The UR5 occlusion scenario (inverse-Jacobian law, 15 Hz, 14 s; the kinematic and
    transpose laws: docs/vision.md's table): the forearm covers the marker
    mid-task; every frame without a detection is one the arm covers (counted exactly, as
    occluded) or one where it crosses the marker, found but not a square (rejected), the loop
    misses them (within the latency), its estimates stand still while the measurement is
    missing, and it tracks again after the occlusion (the inverse-Jacobian law too: with the
    half-covered detections delivered it diverged after the occlusion)."""
    from visadapt.experiments.scenarios.config import load_scenario_file
    from visadapt.experiments.servo_runs import run_scenario as run_vision

    sc, opts = load_scenario_file("examples/ur5_occlusion.toml")
    settings = opts["vision"]
    res = run_vision(sc.with_(duration=14.0), "inverse-jacobian", vision=settings, camera_hz=15.0,
                     marker=opts["marker"])
    f, acc, s = res.vision_frames, res.metadata["vision"], res.summary()
    missing, occluded = f["state"] != 0, f["state"] == 2
    assert 20 <= occluded.sum() == s["occluded_frames"] == acc["occluded"]
    # the others: found with the forearm across the marker, not a square (rejected)
    assert missing.sum() == s["lost_frames"] == acc["occluded"] + acc["rejected"]
    assert (f["covered"][occluded]).all() and np.isin(f["state"][missing], (2, 4)).all()
    t_frames = np.arange(f["state"].size) / 15.0
    assert 5.0 < t_frames[missing].min() and t_frames[missing].max() < 12.0
    assert acc["lost"] - 1 <= res.metadata["missed_frames"] <= acc["lost"]
    # over the longest run of missing frames, from the delivery of its first (one frame late)
    # to the next good one, the estimates stand still (adaptation paused)
    j = np.flatnonzero(missing)
    runs = np.split(j, np.flatnonzero(np.diff(j) > 1) + 1)
    run = max(runs, key=len)
    paused = (res.t > (run[0] + 1) / 15.0 + 0.002) & (res.t < (run[-1] + 2) / 15.0 - 0.002)
    est = res.estimates[paused]
    assert paused.sum() > 1000 and np.array_equal(est, np.broadcast_to(est[0], est.shape))
    e = res.error_norm
    # at 15 Hz it meets the marker 32 px off and settles over ~4 s (3.7 px at 13-14 s;
    # with the half-covered detections delivered: 122 px)
    assert res.status == "ok" and e[res.t >= 13.0].max() < 5.0
