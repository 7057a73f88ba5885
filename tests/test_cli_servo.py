"""``visadapt servo``: the command for the cell, dry-run against franky-sim with a camera
that is a video file the test renders (the marker where the FR3's tool is)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from visadapt.cli.main import main
from visadapt.cli.servo import marker_features, parse_marker
from visadapt.errors import InputError


def test_marker_spec_parses_and_bad_ones_name_the_format():
    assert parse_marker("aruco:4x4_50:7:0.04") == ("4x4_50", 7, 0.04)
    assert parse_marker("apriltag:36h11:0:0.05") == ("apriltag_36h11", 0, 0.05)
    for bad in ("aruco:4x4_50:7", "qr:x:1:0.1", "aruco:4x4_50:x:0.04", "aruco:4x4_50:1:-1"):
        with pytest.raises(InputError, match="--marker"):
            parse_marker(bad)
    assert np.allclose(np.array(marker_features("corners", 0.04))[2], [0.02, 0.02, 0.0])


def test_servo_refuses_a_camera_that_does_not_exist(capsys):
    code = main(["servo", "--driver", "franky", "--host", "127.0.0.1", "--camera",
                 "/nonexistent.mkv", "--marker", "aruco:4x4_50:7:0.04", "--camera-eye", "1",
                 "1", "1", "--camera-target", "0", "0", "0"])
    assert code == 2 and "not a device index, an existing video file" in capsys.readouterr().err


@pytest.mark.slow
def test_servo_dry_run_on_franky_sim_moves_nothing_and_saves_the_run(tmp_path):
    pytest.importorskip("franky_sim")
    pytest.importorskip("franky")
    import cv2
    from franky_sim import SimulationServer
    from franky_sim.mujoco_simulator import MujocoSimulator

    from visadapt import PinholeCamera, load_robot
    from visadapt.vision.marker import Marker, render

    q_sim = np.array([0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785])
    robot = load_robot("fr3", features=[[0.0, 0.0, 0.0]])
    p0 = robot.feature_positions(q_sim)[0]
    eye, target = p0 + [0.6, 0.2, 0.4], p0
    cam = PinholeCamera.look_at(eye=eye, target=target, fx=800, width=640, height=480)
    marker = Marker.facing(robot, cam, q_sim, side=0.04, marker_id=7)
    corners = cam.project(robot.with_features(marker.corners()).feature_positions(q_sim))
    video = str(tmp_path / "camera.mkv")
    out = cv2.VideoWriter(video, cv2.VideoWriter_fourcc(*"FFV1"), 30.0, (640, 480), False)
    frame = render(marker, corners, 640, 480)
    for _ in range(90):
        out.write(frame)
    out.release()

    sim = MujocoSimulator()
    sim.init()
    sim_robot = sim.add_robot()
    server = SimulationServer(sim)
    server.init()
    server.run_async()
    try:
        code = main(["servo", "--driver", "franky", "--host", sim_robot.hostname, "--camera",
                     video, "--marker", "aruco:4x4_50:7:0.04", "--camera-eye", *map(str, eye),
                     "--camera-target", *map(str, target), "--fx", "800", "--law",
                     "kinematic", "--duration", "0.5", "--dry-run", "--out",
                     str(tmp_path / "run")])
        q_after = np.array(sim_robot._get_state().q)
    finally:
        server.cleanup()
    assert code == 0
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["robot"] == "fr3"
    assert summary["task_initial_error_px"] == pytest.approx(np.hypot(30.0, 20.0), abs=2.0)
    assert np.abs(q_after - q_sim).max() < 2e-3  # nothing was sent
