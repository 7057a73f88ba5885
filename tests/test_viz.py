"""Meshcat views (visadapt.viz.viewer): lazy import, recorded HTML rendered in headless Chromium,
and the live server's cleanup.

Chromium is required (CI installs it): without it the screenshot tests fail, they do not skip.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import urllib.parse

import numpy as np
import pinocchio as pin
import pytest
from PIL import Image
from proc_net import listening

from visadapt.camera.pinhole import PinholeCamera
from visadapt.errors import ShapeError, VisadaptError
from visadapt.model.robot import load_robot
from visadapt.viz import scene as viz_scene
from visadapt.viz import screenshot
from visadapt.viz import viewer as viz

#: A bent pose per arm, and the feature points (end-effector frame) [m].
POSES = {
    "panda": ([0.0, 0.3, 0.0, -2.0, 0.0, 1.8, 0.0], [[0, 0, 0.1], [0.06, 0, 0.1], [0, 0.06, 0.1]]),
    "paper_3dof": ([0.3, 0.6, -1.2], [[0.0, 0.0, 0.0]]),
}
SIZE = (640, 480)


def _run(name: str, frames: int = 4):
    """A short synthetic motion: a few configurations around a bent pose, seen by a camera
    in front of the hand."""
    angles, features = POSES[name]
    robot = load_robot(name).with_features(features)
    reach = np.linalg.norm(robot.feature_positions(robot.configuration(np.zeros(robot.nv))))
    a = np.array([np.asarray(angles) + 0.15 * np.sin(k) for k in range(frames)])
    q = np.array([robot.configuration(ak) for ak in a])
    hand = robot.feature_positions(q[0]).mean(axis=0)
    camera = PinholeCamera.look_at(eye=hand + reach * np.array([1.2, 0.7, 0.6]), target=hand)
    x = np.array([camera.project(robot.feature_positions(qk)).ravel() for qk in q])
    t = np.linspace(0.0, 0.3, frames)
    return robot, camera, t, q, x, x + 25.0


def _screen(view, points, size):
    """Pixels of base-frame points in meshcat's view (75 deg vertical FOV, z up)."""
    eye, target = view
    f = (target - eye) / np.linalg.norm(target - eye)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = np.asarray(points) - eye
    focal = size[1] / 2 / np.tan(np.deg2rad(75.0) / 2)
    return np.c_[size[0] / 2 + focal * (d @ r) / (d @ f), size[1] / 2 - focal * (d @ u) / (d @ f)]


def _require_browser() -> None:
    try:
        screenshot.find_browser()
    except screenshot.BrowserNotFound as exc:
        pytest.fail(f"{exc}. The viz tests need headless Chromium (CI installs it).")


def test_import_does_not_import_meshcat():
    code = (
        "import sys, visadapt, visadapt.viz.viewer\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'meshcat')\n"
        "assert not bad, bad\n"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_frames_subsample_to_fps():
    t = np.arange(0.0, 1.0005, 0.001)
    idx = viz_scene._frames(t, 30)
    assert len(idx) == 31 and idx[0] == 0 and np.all(np.diff(idx) > 0)
    assert np.allclose(t[idx], np.arange(31) / 30, atol=1e-3)


def test_record_html_checks_shapes(tmp_path):
    robot, camera, t, q, x, x_d = _run("paper_3dof")
    with pytest.raises(ShapeError):
        viz.record_html(robot, camera, t, q, x[:, :1], x_d, tmp_path / "bad.html")


@pytest.mark.parametrize("name", ["panda", "paper_3dof"])
def test_recorded_scene_shows_the_robot(name, tmp_path):
    _require_browser()
    robot, camera, t, q, x, x_d = _run(name)
    est = camera.perturbed(np.random.default_rng(0), intrinsics=0.1)
    shots = {}
    for show in (True, False):
        html = viz.record_html(robot, camera, t, q, x, x_d, tmp_path / f"{show}.html",
                               camera_estimated=est, show_robot=show)
        page = html.read_text(encoding="utf-8")
        assert "<script src=" not in page and "MeshCat.Viewer" in page  # self-contained
        png = screenshot.screenshot_html(html, tmp_path / f"{show}.png", size=SIZE)
        shots[show] = np.asarray(Image.open(png).convert("RGB"), dtype=int)
    with_robot, without = shots[True], shots[False]
    assert with_robot.shape == (SIZE[1], SIZE[0], 3)

    # the scene without the arm still shows the red feature points and the dark frustum
    red = (without[..., 0] > 150) & (without[..., 1] < 90) & (without[..., 2] < 90)
    dark = without.sum(axis=-1) < 200
    assert red.sum() > 10 and dark.sum() > 100

    # where the arm stands (its joints at the last frame, as meshcat projects them), the two
    # shots differ; elsewhere they do not
    scene = viz_scene.Scene(robot, camera)  # same defaults as record_html: same view
    scene.set_view()
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q[-1])
    joints = [M.translation for M in data.oMi] + list(robot.feature_positions(q[-1]))
    px = _screen(scene.view, joints, SIZE)
    margin = 0.04 * SIZE[0]
    (u0, v0), (u1, v1) = px.min(axis=0) - margin, px.max(axis=0) + margin
    diff = np.abs(with_robot - without).max(axis=-1) > 40
    uu, vv = np.meshgrid(np.arange(SIZE[0]), np.arange(SIZE[1]))
    box = (uu >= u0) & (uu <= u1) & (vv >= v0) & (vv <= v1)
    assert diff.sum() > 200, "the robot is missing from the shot"
    assert diff[box].sum() > 0.05 * box.sum(), "the robot is not drawn where it stands"
    assert diff[box].sum() > 0.9 * diff.sum(), "pixels changed away from the robot"


def test_screenshot_without_browser(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("VISADAPT_BROWSER", raising=False)
    (tmp_path / "page.html").write_text("<html></html>")
    with pytest.raises(screenshot.BrowserNotFound) as info:
        screenshot.screenshot_html(tmp_path / "page.html", tmp_path / "page.png")
    assert isinstance(info.value, VisadaptError) and "chromium" in str(info.value).lower()


# -- the live server ------------------------------------------------------------------------


def _meshcat_servers() -> set[int]:
    """Our child processes running a meshcat server."""
    found = set()
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                cmd = f.read()
        except OSError:
            continue
        if ppid == os.getpid() and b"meshcat.servers.zmqserver" in cmd:
            found.add(int(entry))
    return found


def _sockets(url: str) -> set[str]:
    """Inodes of the sockets listening on ``url``'s port (see ``proc_net``)."""
    return set(listening(urllib.parse.urlparse(url).port))


def test_show_live_stops_its_server(monkeypatch, capsys):
    robot, camera, t, q, x, x_d = _run("paper_3dof", frames=1)
    seen = {}

    def enter(prompt=""):  # the user presses Enter: look at the server first
        seen["servers"] = _meshcat_servers()
        seen["out"] = capsys.readouterr().out  # the viewer's address is printed before the prompt
        seen["sockets"] = set().union(*(_sockets(u) for u in re.findall(r"http://\S+", seen["out"])))
        return ""

    monkeypatch.setattr("builtins.input", enter)
    before = _meshcat_servers()
    url = viz.show_live(robot, camera, t, q, x, x_d)
    assert url in seen["out"] and seen["sockets"], seen
    assert len(seen["servers"] - before) == 1, "show_live should start one meshcat server"
    assert not (seen["servers"] & _meshcat_servers()), "the server outlived show_live"
    assert not seen["sockets"] & _sockets(url), "the server's socket is still listening"


def test_show_live_stops_its_server_on_error(monkeypatch):
    robot, camera, t, q, x, x_d = _run("paper_3dof", frames=1)

    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(viz, "Scene", broken)
    before = _meshcat_servers()
    with pytest.raises(RuntimeError, match="boom"):
        viz.show_live(robot, camera, t, q, x, x_d, block=False)
    assert _meshcat_servers() == before
