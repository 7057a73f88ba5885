"""The rendered scene: MuJoCo draws the arm and its marker exactly where visadapt's pinhole
camera projects them; the meshes are simplified within a cell; the arm can cover the marker."""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("cv2")
pytest.importorskip("mujoco")

from visadapt import load_robot  # noqa: E402
from visadapt.errors import InputError  # noqa: E402
from visadapt.experiments.scenarios.generic import arm_scenario  # noqa: E402
from visadapt.vision import MarkerCamera, MarkerDetector, VisionSettings  # noqa: E402
from visadapt.vision.scene import SceneRenderer, simplified  # noqa: E402


@functools.cache
def panda_scene():
    robot = load_robot("panda", features=[[0.0, 0.0, 0.1]])
    sc = arm_scenario(robot, duration=5.0)
    # an off-centre principal point and fx != fy: a convention slip shows as a bias
    cam = replace(sc.camera, u0=300.0, v0=252.0, fy=770.0)
    settings = VisionSettings(render="robot", features="marker")
    marker = settings.marker_for(robot, cam, sc.q0)
    return robot, sc, cam, marker, SceneRenderer(robot, cam, marker)


def test_the_rendered_marker_lies_where_the_pinhole_camera_projects_it():
    """Detected corners of MuJoCo frames against PinholeCamera.project of the marker's corners:
    sub-pixel, no bias (0.5 px would be a pixel-centre slip, 1 px a principal-point sign)."""
    robot, sc, cam, marker, scene = panda_scene()
    det = MarkerDetector(marker.dictionary)
    corners = robot.with_features(marker.corners())
    rng = np.random.default_rng(4)
    errs = []
    for _ in range(6):
        q = robot.configuration(robot.angles(sc.q0) + 0.08 * rng.standard_normal(robot.nv))
        frame = scene.render(q)
        assert frame.shape == (480, 640) and frame.dtype == np.uint8
        found = det.find(frame, marker.marker_id)
        assert found is not None
        errs.append(found - cam.project(corners.feature_positions(q)))
        assert not scene.hidden(q, corners.feature_positions(q))
    errs = np.array(errs)
    assert np.abs(errs.reshape(-1, 2).mean(axis=0)).max() < 0.1
    norms = np.linalg.norm(errs, axis=2)
    assert norms.mean() < 0.35 and norms.max() < 0.8


@pytest.mark.slow
def test_the_arm_covers_the_marker_and_the_frame_is_counted_occluded():
    """A camera behind the hand: the hand is between it and the marker, which the detector
    does not find; the frame is missing and counted as occluded, not merely lost."""
    robot, sc, cam, marker, _ = panda_scene()
    p = robot.feature_positions(sc.q0)[0]
    settings = VisionSettings(render="robot", features="marker", standoff=-0.12)  # behind it
    m = settings.marker_for(robot, cam, sc.q0)
    r4 = settings.robot_for(robot, m)
    camera = MarkerCamera(r4, cam, m, render="robot", features="marker", latency_frames=0)
    camera.reset()
    x = cam.project(r4.feature_positions(sc.q0)).ravel()
    out = camera.capture(sc.q0, x)
    acc = camera.accuracy()
    assert out.shape == (8,) and np.isnan(out).all()
    assert acc["lost"] == acc["occluded"] == acc["covered"] == 1
    assert np.linalg.norm(m.centre - robot.features[0]) == pytest.approx(0.12)
    assert p[2] > 0  # (the hand above the floor)
    camera.close()


def test_mesh_simplification_stays_within_a_cell():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(2000, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True) * 10  # a sphere of 0.1 m
    faces = rng.integers(0, 2000, size=(4000, 3)).astype(np.int32)
    vs, fs = simplified(v, faces, 0.02)
    assert len(vs) < len(v) / 4 and len(fs) < len(faces)
    assert fs.max() < len(vs) and (fs[:, 0] != fs[:, 1]).all()
    # every original vertex has its merged one within a cell's diagonal
    d = np.linalg.norm(v[:, None, :] - vs[None, :, :], axis=2).min(axis=1)
    assert d.max() <= 0.02 * np.sqrt(3)
    assert simplified(v, faces, 0.0)[0] is v


def test_bad_render_settings_are_refused():
    robot, sc, cam, marker, _ = panda_scene()
    with pytest.raises(InputError, match="exposure"):
        SceneRenderer(robot, cam, marker, exposure=-1.0)
    with pytest.raises(InputError, match="image size"):
        SceneRenderer(robot, replace(cam, width=None), marker)
    with pytest.raises(InputError, match="render 'robot'"):
        VisionSettings(exposure=0.01)
    with pytest.raises(InputError, match="does not belong"):
        VisionSettings(detector="apriltag", dictionary="4x4_50")


def test_motion_blur_and_exposure_noise_are_seeded_and_change_the_frame():
    robot, sc, cam, marker, scene = panda_scene()
    still = scene.render(sc.q0)
    dq = np.zeros(robot.nv)
    dq[0] = 1.0  # [rad/s]
    try:
        scene.exposure, scene.exposure_noise = 0.02, 0.05
        scene.reset()
        a = scene.render(sc.q0, dq, blur_px=6.0)
        scene.reset()
        b = scene.render(sc.q0, dq, blur_px=6.0)
        c = scene.render(sc.q0, dq, blur_px=6.0)
    finally:
        scene.exposure, scene.exposure_noise = 0.0, 0.0
    assert np.array_equal(a, b) and not np.array_equal(b, c)  # seeded: the gain per frame
    assert np.abs(a.astype(int) - still).max() > 30  # the moving arm smears
    assert np.array_equal(scene.render(sc.q0), still)


@pytest.mark.slow
def test_the_vision_bench_script_runs(tmp_path):
    import os
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, os.path.join(root, "scripts", "vision_bench.py"), "2"],
                         capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-2000:]
    rows = [r for r in out.stdout.splitlines() if r.startswith("| panda") or r.startswith("| ur5")]
    assert len(rows) == 5 and all("| 0 |" in r for r in rows)  # nothing lost
