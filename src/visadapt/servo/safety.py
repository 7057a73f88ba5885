"""The supervisor as the servo loop runs it: a driver's set-up, one current state.

:class:`LoopSafety` holds the :class:`~.supervisor.Supervisor` of one
:class:`~visadapt.servo.ServoLoop` and its current :class:`~.supervisor.SupervisorState`
(the loop's only mutable safety record), and does what the loop needs from a driver: its
period, joint names and command kind, and the model without gravity when the robot
compensates it itself (:func:`driver_model`, a copy: the user's model is never edited). It
adds nothing to the law (Theorem 1's proof is the supervisor's to keep or leave, see
:mod:`~.supervisor`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin

from ..drivers.protocol import UnsupportedCommand, check_driver
from .command import ServoCommand
from .supervisor import Limits, Supervisor, diverged_thresholds, refuse_setup

__all__ = ["LoopSafety", "driver_model"]


def driver_model(robot, driver):
    """The robot model the law uses with ``driver``: a copy with zero gravity when the
    driver's robot compensates gravity itself (libfranka does), else ``robot``."""
    check_driver(driver)
    if not driver.compensates_gravity:
        return robot
    model = pin.Model(robot.model)
    model.gravity.linear = np.zeros(3)
    return replace(robot, model=model)


class LoopSafety:
    """The supervisor of one servo loop (module docstring).

    Args:
        robot: the model the law uses (its URDF limits; gravity for the safe torque).
        camera: the nominal camera (the set-up checks); kind: "torque" or "velocity".
        driver: the :class:`~visadapt.drivers.Driver` (its torque rate, its gravity), or None.
        supervisor: a :class:`~.supervisor.Supervisor` (default: one from the limits).
    """

    def __init__(self, robot, camera, kind: str, driver=None, supervisor=None):
        self.robot, self.camera, self.kind = robot, camera, kind
        if supervisor is None:
            gravity = None
            if kind == "torque" and robot.model.gravity.linear.any():
                data = robot.model.createData()
                gravity = lambda q: pin.computeGeneralizedGravity(robot.model, data, q)  # noqa: E731
            supervisor = Supervisor(Limits.from_model(robot.model, driver), kind,
                                    gravity=gravity)
        self.supervisor = supervisor
        self.state = None

    @classmethod
    def of(cls, robot, camera, kind: str, driver, limits) -> LoopSafety | None:
        """The safety of a :class:`~visadapt.servo.ServoLoop` built with ``driver`` and
        ``limits``: a Supervisor given as ``limits`` runs; with a driver one is built unless
        ``limits`` is False; else none. A law whose command kind the driver lacks is
        refused (:class:`~visadapt.drivers.UnsupportedCommand`)."""
        if driver is not None:
            refuse_setup(camera, law_kind=kind, driver=driver)
        if isinstance(limits, Supervisor):
            if limits.kind != kind:
                raise UnsupportedCommand(kind, limits.kind, "the supervisor")
            return cls(robot, camera, kind, driver, limits)
        if driver is None or limits is False:
            return None
        return cls(robot, camera, kind, driver)

    def command_limits(self) -> np.ndarray:
        """The supervisor's command limits (nv,): effort [N m] or velocity [rad/s]."""
        lim = self.supervisor.limits
        return lim.effort if self.kind == "torque" else lim.velocity

    def thresholds(self) -> tuple[float, float]:
        """The Diverged bounds (joint speed [rad/s], image error [px]) from the limits."""
        w, h = self.camera.width or 1e4, self.camera.height or 1e4
        return diverged_thresholds(self.supervisor.limits, w, h, self.robot.n_features)

    def start(self, t: float, q, target_points) -> None:
        """Refuse what cannot be done from ``q`` [rad] at ``t`` [s] (the camera guess must
        see the marker, the target lie in the image, the arm be inside its limits), then a
        fresh state."""
        refuse_setup(self.camera, target_points=target_points,
                     marker_points=self.robot.feature_positions(q))
        self.state = self.supervisor.start(t, np.asarray(q, dtype=float))

    @property
    def stopped(self) -> str | None:
        """Why the arm is stopped (latched), or None."""
        return self.state.stopped if self.state is not None else None

    def frame(self, t_cap: float, x, x_pred) -> bool:
        """Gate a frame ``x`` [px] captured at ``t_cap`` [s] against the prediction
        ``x_pred`` [px]; False: an outlier, to drop (a frame with lost points passes: the
        loop counts it as missed)."""
        before = self.state.outliers
        _, self.state = self.supervisor.frame(self.state, t_cap, x, x_pred)
        return self.state.outliers == before

    def command(self, servo, t: float, q, dq, cmd, sent, clipped):
        """``(what to send, clipped per joint)`` at ``t`` [s] for the law's ``cmd`` (``sent``
        already within the command limits); a new stop sets the loop's ``run_status``."""
        sup = self.supervisor
        self.state = sup.check(self.state, t, q, dq)
        out, limited, self.state = sup.command(self.state, t, q, dq, sent, clipped=True)
        if not limited:
            return sent, clipped
        if self.state.stopped is not None and servo.run_status == "ok":
            servo.run_status = (f"aborted: safety stop: {self.state.stopped} at t = "
                                f"{t - servo.t0:.4f} s")
        return out, out != cmd

    def hold(self, servo, t: float, q, dq) -> ServoCommand:
        """A tick of ``servo`` at ``t`` [s] after a stop: the safe command, nothing else
        runs."""
        servo._t_last = t
        sent, _, self.state = self.supervisor.command(self.state, t, q, dq, np.zeros(len(dq)))
        if servo.run_status == "ok":
            servo.run_status = f"aborted: safety stop: {self.stopped} at t = {t - servo.t0:.4f} s"
        servo.updates += 1
        xm, dxm, _ = servo.frames.at(t)
        xd = servo.target(t - servo.t0)[0]
        driver = servo.joints.to_driver(sent) if servo.joints is not None else None
        return ServoCommand(sent, driver, self.kind, np.ones(len(dq), bool), xm, dxm, xd,
                            "stale", False, None, servo.task, t - servo.t0, self.stopped)

    def latch(self, reason: str) -> None:
        """Latch a stop (a Diverged, a controller fault)."""
        self.state = self.supervisor.stop(self.state, reason)

    def reset(self, t: float, q) -> None:
        """Clear the latched stop at ``t`` [s], the arm at ``q`` [rad] (the counters stay)."""
        self.state = self.supervisor.reset(self.state, t, np.asarray(q, dtype=float))

    def counters(self) -> dict:
        """Outlier frames dropped and updates the limits changed."""
        s = self.state
        return {"outlier_frames": s.outliers if s else 0, "limited_updates": s.limited if s else 0}
