"""A live Meshcat view of an arm being servoed, off the control path.

:class:`LiveView` shows the arm, the camera guess and the image points while a control loop
runs (``visadapt servo --meshcat``). The drawing runs in ANOTHER PROCESS (its own
interpreter: its work never holds the control loop's GIL) with its own meshcat server,
listening on 127.0.0.1 unless told otherwise. The control loop only calls
:meth:`LiveView.offer` every tick: below the view's rate (default 10 Hz) that is one
comparison; at it, the joint angles and image points are copied into shared memory (a few
dozen floats, no lock, no wait, no message). The drawing process polls that memory at the
rate and draws the latest state; a state it is slow to draw is simply skipped. The control
loop never waits for the view, and a view that dies (browser, server) never stops the arm.
"""

from __future__ import annotations

import contextlib
import io
import multiprocessing as mp
import os

import numpy as np

from ..errors import InputError, VisadaptError

__all__ = ["LiveView"]


class LiveView:
    """The live view of one arm (module docstring).

    Args:
        robot: ``(urdf or built-in name, load_robot keyword arguments)``: the drawing
            process loads the arm itself (the same model the loop uses).
        camera: the camera to draw (:class:`~visadapt.camera.pinhole.PinholeCamera`; on a
            real cell the guess, the only camera known).
        host: the address the meshcat web server listens on (default: this machine only).
        rate: the drawing rate [Hz] (0 < rate <= 60).
        timeout: how long to wait for the server to start [s].

    Attributes:
        url: the viewer's address (open it in a browser).
        offered: states copied for the view so far.
        due: the time [s] from which the next offer is copied (a loop may test
            ``t >= view.due`` before building what it offers).
    """

    def __init__(self, robot, camera, *, host: str = "127.0.0.1", rate: float = 10.0,
                 timeout: float = 60.0):
        if not (isinstance(rate, (int, float)) and 0 < rate <= 60):
            raise InputError(f"live view rate must be in (0, 60] Hz, got {rate!r}")
        from ..model.robot import load_robot

        spec, kw = robot
        model = load_robot(spec, **kw)
        self.nq, self.n2 = model.nq, 2 * model.n_features
        self.period = 1.0 / float(rate)
        ctx = mp.get_context("spawn")  # (no fork: the parent may run a driver's threads)
        # [sequence number, states drawn, q, x, x_d]
        self._shm = ctx.RawArray("d", 2 + self.nq + 2 * self.n2)
        self._buf = np.frombuffer(self._shm, dtype=float)
        self._q = self._buf[2:2 + self.nq]
        self._x = self._buf[2 + self.nq:2 + self.nq + self.n2]
        self._xd = self._buf[2 + self.nq + self.n2:]
        self._stop = ctx.Event()
        parent, child = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_draw, args=(robot, camera, host, self.period,
                                                     self._shm, self._stop, child),
                                 daemon=True, name="visadapt-live-view")
        self._proc.start()
        child.close()
        self.url = None
        try:
            if not parent.poll(timeout):
                raise VisadaptError(f"the live view did not start within {timeout:g} s")
            kind, text = parent.recv()
        except EOFError:
            kind, text = "error", "the drawing process exited at start-up"
        finally:
            parent.close()
        if kind != "url":
            self.close()
            raise VisadaptError(f"live view: {text}")
        self.url = text
        self.due = -np.inf
        self.offered = 0

    def offer(self, t: float, q, x, x_d) -> None:
        """Offer the state at ``t`` [s] (any increasing clock): ``q`` (nq,) [rad] the model
        configuration, ``x`` and ``x_d`` (2N,) [px] the image points and the target. Copied
        at most once per period, never waits."""
        if t < self.due:
            return
        self.due = t + self.period
        self._q[:] = q
        self._x[:] = x
        self._xd[:] = x_d
        self._buf[0] += 1.0  # (written last: the drawing process checks it around its copy)
        self.offered += 1

    @property
    def drawn(self) -> int:
        """States the drawing process has drawn so far."""
        return int(self._buf[1])

    @property
    def alive(self) -> bool:
        """Whether the drawing process is running."""
        return self._proc.is_alive()

    def close(self, timeout: float = 5.0) -> None:
        """Stop the drawing process and its server, waiting at most ``timeout`` [s] before
        killing it (idempotent)."""
        self._stop.set()
        self._proc.join(timeout)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(timeout)

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _draw(robot, camera, host, period, shm, stop, pipe) -> None:  # pragma: no cover - a child
    """The drawing process: a meshcat server, the scene, then the latest state each period
    until ``stop`` is set or the parent is gone."""
    proc = viewer = None
    try:
        from ..model.robot import load_robot
        from .scene import Scene, _meshcat
        from .server import start_server, stop_server

        spec, kw = robot
        model = load_robot(spec, **kw)
        meshcat = _meshcat()
        proc, zmq_url = start_server(host)
        with contextlib.redirect_stdout(io.StringIO()):
            viewer = meshcat.Visualizer(zmq_url=zmq_url)
        scene = Scene(model, camera, viewer=viewer)
        scene.set_view()
        pipe.send(("url", viewer.url()))
    except Exception as exc:
        pipe.send(("error", f"{type(exc).__name__}: {exc}"))
        stop_server(proc)
        return
    finally:
        pipe.close()
    buf = np.frombuffer(shm, dtype=float)
    nq, n2 = model.nq, 2 * model.n_features
    ppid, seen = os.getppid(), 0.0
    try:
        while not stop.wait(period) and os.getppid() == ppid:
            seq = buf[0]
            if seq == seen:
                continue
            state = buf.copy()
            if state[0] != buf[0] or state[0] != seq:  # written while copied: next period
                continue
            seen = seq
            scene.show(state[2:2 + nq], state[2 + nq:2 + nq + n2], state[2 + nq + n2:])
            buf[1] += 1.0
    finally:
        viewer.window.zmq_socket.close(linger=0)
        stop_server(proc)
