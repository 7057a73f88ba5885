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


Q_SIM = np.array([0.0, 0.0, 0.0, -1.57, 0.0, 1.57, 0.785])  # franky-sim's start pose


def _marker_video(path, seconds: float = 3.0):
    """A 30 fps video of marker 7 where the FR3's tool is at ``Q_SIM``, seen by a camera
    0.6 m away; returns ``(eye, target)`` of that camera [m]."""
    import cv2

    from visadapt import PinholeCamera, load_robot
    from visadapt.vision.marker import Marker, render

    robot = load_robot("fr3", features=[[0.0, 0.0, 0.0]])
    p0 = robot.feature_positions(Q_SIM)[0]
    eye, target = p0 + [0.6, 0.2, 0.4], p0
    cam = PinholeCamera.look_at(eye=eye, target=target, fx=800, width=640, height=480)
    marker = Marker.facing(robot, cam, Q_SIM, side=0.04, marker_id=7)
    corners = cam.project(robot.with_features(marker.corners()).feature_positions(Q_SIM))
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 30.0, (640, 480), False)
    frame = render(marker, corners, 640, 480)
    for _ in range(int(30 * seconds)):
        out.write(frame)
    out.release()
    return eye, target


def _servo_args(host, video, eye, target, *extra):
    return ["servo", "--driver", "franky", "--host", host, "--camera", str(video), "--marker",
            "aruco:4x4_50:7:0.04", "--camera-eye", *map(str, eye), "--camera-target",
            *map(str, target), "--fx", "800", "--law", "kinematic", *extra]


@pytest.mark.slow
def test_servo_dry_run_on_franky_sim_moves_nothing_and_saves_the_run(tmp_path):
    pytest.importorskip("franky_sim")
    pytest.importorskip("franky")
    from visadapt.experiments.bench.realtime import franky_sim_server

    video = tmp_path / "camera.mkv"
    eye, target = _marker_video(video, 10.0)  # (played in real time; the set-up may take seconds)
    sim_robot, server = franky_sim_server()
    try:
        code = main(_servo_args(sim_robot.hostname, video, eye, target, "--duration", "0.5",
                                "--dry-run", "--out", str(tmp_path / "run")))
        q_after = np.array(sim_robot._get_state().q)
    finally:
        server.cleanup()
    assert code == 0
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["robot"] == "fr3"
    assert summary["task_initial_error_px"] == pytest.approx(np.hypot(30.0, 20.0), abs=2.0)
    assert np.abs(q_after - Q_SIM).max() < 2e-3  # nothing was sent


@pytest.mark.slow
def test_servo_dry_run_with_a_live_meshcat_view_draws_without_holding_the_loop(
        tmp_path, monkeypatch, capsys):
    """``--meshcat`` on an arm at rest behind the Driver protocol (a fake arm whose clock
    runs at 1 kHz of wall time, as a real driver's read blocks) and a recorded video."""
    import time

    import visadapt.cli.servo as cli_servo
    from visadapt import load_robot
    from visadapt.experiments.fake import FakeDriver

    class RestingArm(FakeDriver):  # a dry run sends nothing: the clock runs on by itself
        def read(self):  # blocks as a real driver's read does: asleep, the GIL released
            self._due = getattr(self, "_due", time.perf_counter()) + self.period
            time.sleep(max(0.0, self._due - time.perf_counter()))
            self.time += self.period
            return super().read()

    def resting_arm(args, kind):
        return RestingArm(load_robot("fr3"), kind, q0=Q_SIM)

    monkeypatch.setattr(cli_servo, "_driver", resting_arm)
    video = tmp_path / "camera.mkv"
    eye, target = _marker_video(video, 10.0)  # (the loop's set-up may take seconds)
    code = main(_servo_args("fake", video, eye, target, "--duration", "1.0", "--dry-run",
                            "--meshcat", "--out", str(tmp_path / "run")))
    captured = capsys.readouterr()
    text = captured.out
    assert code == 0, text + captured.err
    assert "Meshcat view at http://127.0.0.1:" in text
    drawn, offered = map(int, text.split("Meshcat drew ")[1].split(" states")[0].split(" of "))
    assert 8 <= offered <= 11 and 1 <= drawn <= offered  # 10 Hz over 1 s
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["robot"] == "fr3"
