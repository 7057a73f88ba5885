"""3-D views of a visual-servoing run with Meshcat.

The scene shows the arm (its URDF meshes through Pinocchio's ``MeshcatVisualizer``), the
fixed camera as a frustum at its true pose (and, optionally, a second frustum where the
estimated parameters put it), the feature points on the end effector, and the image plane:
a rectangle inside the frustum on which the current (red) and desired (green) image points
are drawn at their back-projected positions. The desired trajectory appears as the rays
from the camera centre through the desired pixels, and as the curve of desired points at
the features' depth.

* :func:`record_html` writes a self-contained, animated HTML page (no server, no network).
* :func:`screenshot_html` renders such a page to PNG with headless Chromium.
* :func:`show_live` serves the run in a meshcat server and always stops that server. The
  server it starts listens on 127.0.0.1 only (meshcat's own launcher binds its web server to
  every interface), unless ``host=`` says otherwise.

Meshes resolve inside the robot's package folders only; one that is missing or would lie
outside them is drawn as a placeholder box with a warning (:meth:`RobotModel.geometry`).

meshcat is imported inside the functions: ``import visadapt`` does not import it.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np

from ..errors import ShapeError
from ..runtime.storage import atomic_write
from .scene import COLORS, LABELS, Scene, _meshcat
from .server import start_server, stop_server


def legend_text(camera_estimated: bool = True) -> str:
    """The scene's colour key as one line of text (what each colour shows)."""
    names = {0x202020: "black", 0xFF8C00: "orange", 0xD62728: "red", 0x2CA02C: "green"}
    return "; ".join(f"{names.get(COLORS[k], hex(COLORS[k]))}: {LABELS[k]}" for k in LABELS
                     if k != "estimated" or camera_estimated)


def _check_run(robot, t, q, x, x_d):
    t = np.asarray(t, dtype=float)
    q, x, x_d = (np.asarray(a, dtype=float) for a in (q, x, x_d))
    T, n2 = len(t), 2 * robot.n_features
    if t.ndim != 1 or T < 1:
        raise ShapeError("t", (-1,), t.shape)
    for name, arr, width in (("q", q, robot.nq), ("x", x, n2), ("x_d", x_d, n2)):
        if arr.shape != (T, width):
            raise ShapeError(name, (T, width), arr.shape)
    return t, q, x, x_d


def _build(robot, camera, t, q, x, x_d, camera_estimated, viewer, fps, play, repetitions,
           view, scene_kw):
    t, q, x, x_d = _check_run(robot, t, q, x, x_d)
    scene = Scene(robot, camera, camera_estimated, viewer, **scene_kw)
    scene.draw_paths(q, x, x_d)
    scene.set_view(**(view or {}))
    scene.show(q[0], x[0], x_d[0])
    if len(t) > 1:
        scene.viewer.set_animation(scene.animation(t, q, x, x_d, fps), play=play,
                                   repetitions=repetitions)
    return scene


# -- public entry points ------------------------------------------------------------------------


def record_html(robot, camera, t, q, x, x_d, path, camera_estimated=None, fps: float = 30, *,
                play: bool = True, repetitions: int = 1, view: dict | None = None,
                **scene_kw) -> Path:
    """Write a self-contained animated HTML page of a run.

    Args:
        robot, camera, camera_estimated: as for :class:`Scene`.
        t: ``(T,)`` sample times [s]; q: ``(T, nq)`` configurations; x, x_d: ``(T, 2N)``
            current and desired image points [px].
        path: the ``.html`` file to write.
        fps: animation frame rate; the run is subsampled to it.
        play, repetitions: whether the page starts playing, and how many times.
        view: keyword arguments of :meth:`Scene.set_view` (eye, target, azimuth, ...).
        **scene_kw: ``plane_distance``, ``point_radius``, ``ray_length``, ``show_robot`` of
            :class:`Scene`.

    Returns:
        the path written. The page embeds the meshcat viewer and the meshes (no network).
    """
    scene = _build(robot, camera, t, q, x, x_d, camera_estimated, None, fps, play, repetitions,
                   view, scene_kw)

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(str(path), scene.html().encode("utf-8"))  # never a half-written page
    return path


def show_live(robot, camera, t, q, x, x_d, camera_estimated=None, fps: float = 30, *,
              zmq_url: str | None = None, host: str = "127.0.0.1", open_browser: bool = False,
              block: bool = True, setup_guard=None,
              view: dict | None = None, **scene_kw) -> str:
    """Serve a run in a meshcat server; the browser plays it when it connects.

    Without ``zmq_url`` a meshcat server listening on ``host`` (default 127.0.0.1: this
    machine only) is started, its URL printed, and that server is stopped when this returns
    (also on error, Ctrl-C or SIGTERM turned into an exception by the CLI). With ``zmq_url`` an
    existing server is used (and left running; meshcat blocks if nothing listens there). With
    ``block`` the call waits for Enter (or Ctrl-C) before returning.

    ``setup_guard``: a callable returning a context manager that holds signals back while the
    server starts and the scene is sent (the CLI passes its :class:`~visadapt.cli.interrupts.
    SignalGuard`'s ``during("saving")``). An exception raised by a signal handler in the middle
    of an import or a ZMQ request can be swallowed by a library (trimesh wraps failed optional
    imports) or leave the interpreter unable to exit cleanly; held back, the signal acts once
    the scene is complete, and the server is still stopped. Other arguments (t [s], x and x_d
    [px], fps [frames/s], ...): as for :func:`record_html`. Returns the viewer URL.
    """
    meshcat = _meshcat()
    t, q, x, x_d = _check_run(robot, t, q, x, x_d)
    proc = viewer = None
    try:
        with (setup_guard or contextlib.nullcontext)():
            if zmq_url is None:
                proc, zmq_url = start_server(host)
            with contextlib.redirect_stdout(io.StringIO()):
                viewer = meshcat.Visualizer(zmq_url=zmq_url)
            url = viewer.url()
            print(f"visadapt: meshcat viewer at {url}", flush=True)
            _build(robot, camera, t, q, x, x_d, camera_estimated, viewer, fps, True, 1, view,
                   scene_kw)
            if open_browser:
                viewer.open()
        if block:
            _wait_for_user()
        return url
    finally:
        if viewer is not None:
            viewer.window.zmq_socket.close(linger=0)
        stop_server(proc)  # started here: stop it (None: nothing to do)


def _wait_for_user():
    import time

    try:
        input("visadapt: press Enter (or Ctrl-C) to stop the viewer ")
    except EOFError:  # no terminal: wait for Ctrl-C
        with contextlib.suppress(KeyboardInterrupt):
            while True:
                time.sleep(1)
    except KeyboardInterrupt:
        pass








