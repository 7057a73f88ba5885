"""What one tick of the servo loop returns: :class:`ServoCommand`."""

from __future__ import annotations

import numpy as np

__all__ = ["ServoCommand"]


class ServoCommand:
    """What :meth:`ServoLoop.update` returns.

    Attributes:
        command: the command to send (nv,), model joint order: torques [N m] (``kind ==
            "torque"``) or joint velocities [rad/s] (``"velocity"``), clipped to the limits.
        driver_command: the same in the driver's joint order (with ``joint_names``), else None.
        kind: "torque" or "velocity".
        clipped: per joint, whether the computed command was beyond its limit (nv,) bool.
        x, dx: the image points [px] and velocities [px/s] the controller used.
        x_d: the desired image points [px] at this instant.
        measurement: "new" (a frame arrived), "held" / "predicted" (between frames), "stale"
            (the latest good frame is older than ``stale_after``).
        adapting: whether the estimates integrate this step's rates (not while missing/stale).
        step: the controller's :class:`~visadapt.controllers.StepResult` (error, z_hat,
            sigma_min, s, unclipped command, rates).
    """

    __slots__ = ("command", "driver_command", "kind", "clipped", "x", "dx", "x_d",
                 "measurement", "adapting", "step")

    def __init__(self, command, driver_command, kind, clipped, x, dx, x_d, measurement,
                 adapting, step):
        self.command, self.driver_command, self.kind, self.clipped = (
            command, driver_command, kind, clipped)
        self.x, self.dx, self.x_d, self.measurement, self.adapting, self.step = (
            x, dx, x_d, measurement, adapting, step)

    @property
    def saturated(self) -> bool:
        """Whether any joint's command was clipped."""
        return bool(self.clipped.any())

    @property
    def error_px(self) -> float:
        """Norm of the image error |x - x_d| [px] (of the measurement used)."""
        return float(np.linalg.norm(self.x - self.x_d))
