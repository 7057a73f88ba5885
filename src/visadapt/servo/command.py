"""What one tick of the servo loop returns: :class:`ServoCommand`."""

from __future__ import annotations

import numpy as np

__all__ = ["ServoCommand", "within_limits"]


class ServoCommand:
    """What :meth:`ServoLoop.update` returns.

    Attributes:
        command: the command to send (nv,), model joint order: torques [N m] (``kind ==
            "torque"``) or joint velocities [rad/s] (``"velocity"``), clipped to the limits.
        driver_command: the same in the driver's joint order (with ``joint_names``), else None.
        kind: "torque" or "velocity".
        clipped: per joint, whether the computed command was beyond its limit (nv,) bool.
        x, dx: the image points [px] and velocities [px/s] the controller used.
        x_d: the reference the law tracks at this instant [px] (robust mode: the blend from
            the start image into the task target; paper mode: the task target).
        x_task: the task target at this instant [px] (``x_d`` when no blend).
        error_px: |x - x_task| [px], the error against the TASK target;
            reference_error_px: |x - x_d| [px], against the tracked reference.
        measurement: "new" (a frame arrived), "held" / "predicted" (between frames), "stale"
            (the latest good frame is older than ``stale_after``).
        adapting: whether the estimates integrate this step's rates (not while missing/stale).
        step: the controller's :class:`~visadapt.laws.StepResult` (error, z_hat,
            sigma_min, s, unclipped command, rates); None once stopped.
        stopped: why the supervisor stopped the arm (``command`` is then its safe command,
            latched until :meth:`~visadapt.servo.ServoLoop.reset`), or None.
    """

    __slots__ = ("command", "driver_command", "kind", "clipped", "x", "dx", "x_d",
                 "measurement", "adapting", "step", "stopped", "_task", "_t")

    def __init__(self, command, driver_command, kind, clipped, x, dx, x_d, measurement,
                 adapting, step, task=None, t_rel: float = 0.0, stopped=None):
        self.command, self.driver_command, self.kind, self.clipped = (
            command, driver_command, kind, clipped)
        self.x, self.dx, self.x_d, self.measurement, self.adapting, self.step = (
            x, dx, x_d, measurement, adapting, step)
        self.stopped = stopped
        self._task, self._t = task, t_rel  # the task trajectory (None: x_d), time since start

    @property
    def saturated(self) -> bool:
        """Whether any joint's command was clipped."""
        return bool(self.clipped.any())

    @property
    def x_task(self) -> np.ndarray:
        """The task target at this instant (2N,) [px] (evaluated when read)."""
        if self._task is None:
            return self.x_d
        return np.asarray(self._task(self._t)[0], dtype=float)

    @property
    def error_px(self) -> float:
        """|x - x_task| [px]: the image the controller used against the TASK target."""
        return float(np.linalg.norm(self.x - self.x_task))

    @property
    def reference_error_px(self) -> float:
        """|x - x_d| [px]: against the reference the law tracks (robust mode's blend)."""
        return float(np.linalg.norm(self.x - self.x_d))


def within_limits(cmd: np.ndarray, inv_limits: np.ndarray, limits: np.ndarray) -> bool:
    """Whether every |command| <= its limit (``inv_limits``: 1 / limit, 0 where none; the
    exact test only when a ratio command / limit is within rounding of 1)."""
    r = (cmd * inv_limits).tolist()
    hi, lo = max(r), min(r)
    if hi < 0.999999 and lo > -0.999999:
        return True
    if hi > 1.000001 or lo < -1.000001:
        return False
    return bool((np.abs(cmd) <= limits).all())
