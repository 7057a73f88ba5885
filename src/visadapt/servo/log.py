"""The servo loop's log: the simulator's records, growing, saved in the same format.

:class:`ServoLog` writes the rows of a :class:`~visadapt.simulation.recorder.Recorder` (one
per :meth:`~visadapt.servo.ServoLoop.update`) and doubles its capacity when full, so a loop
of unknown length records like a simulation; :meth:`ServoLog.result` gives a
:class:`~visadapt.simulation.SimulationResult` (``save(folder)`` writes the usual
``summary.json`` and ``result.npz``). Times are since the loop's start [s]. On a real robot
the true image is unknown: ``x`` is then the measurement the controller used (and ``z`` is
NaN), unless a simulation gives the truth with :meth:`ServoLog.truth`.
"""

from __future__ import annotations

import numpy as np

from ..simulation.recorder import Recorder

__all__ = ["ServoLog"]

_ARRAYS = ("t", "q", "dq", "tau", "tau_applied", "dq_cmd", "x", "dx", "x_meas", "dx_meas",
           "x_d", "dx_d", "z", "z_hat", "estimates", "sigma_min", "s", "damped")


class ServoLog:
    """Growing per-update records.

    Args:
        nq, nv, n_points, n_estimates: sizes; torque: whether commands are torques.
        capacity: initial number of rows.
    """

    def __init__(self, nq: int, nv: int, n_points: int, n_estimates: int, torque: bool,
                 capacity: int = 4096):
        self._sizes = (nq, nv, n_points, n_estimates, torque)
        self.rec = Recorder(capacity, 0.0, *self._sizes[:4], torque=torque)
        self.rec.t[:] = np.nan
        self.rows = 0
        self.has_truth = False

    def _grow(self) -> None:
        old = self.rec
        cap = 2 * old.t.size
        new = Recorder(cap, 0.0, *self._sizes[:4], torque=self._sizes[4])
        new.t[:] = np.nan
        for name in _ARRAYS:
            getattr(new, name)[: old.t.size] = getattr(old, name)
        new.last = old.last
        self.rec = new

    def row(self, t_rel: float, q, dq, estimates, x, dx, x_d, dx_d, command, res, applied):
        """Record one update at ``t_rel`` [s] since the start: joint state, the estimates the
        step used, the measurement it was given, the target, its command and diagnostics and
        the command sent (after clipping; recorded as ``tau_applied`` for torques, while a
        velocity command is recorded as computed, ``dq_cmd``)."""
        k = self.rows
        if k >= self.rec.t.size:
            self._grow()
        rec = self.rec
        rec.t[k] = t_rel
        rec.state(k, q, dq, estimates)
        rec.x_meas[k] = x
        rec.dx_meas[k] = dx
        rec.x[k] = x  # replaced by truth() in a simulation
        rec.dx[k] = dx
        rec.x_d[k] = x_d
        rec.dx_d[k] = dx_d
        rec.output(k, command, res)
        rec.applied(k, applied)
        self.rows = k + 1

    def truth(self, x, dx, z) -> None:
        """The true image x [px], dx [px/s] and depths z [m] of the latest row (simulation)."""
        k = self.rows - 1
        self.rec.x[k] = x
        self.rec.dx[k] = dx
        self.rec.z[k] = z
        self.has_truth = True

    def result(self, port, est0, saturated, outside, joint_limits, status: str, metadata: dict):
        """The rows as a :class:`~visadapt.simulation.SimulationResult` (see
        :meth:`~visadapt.simulation.recorder.Recorder.result`)."""
        n = self.rows
        self.rec.last = n - 1
        parts = port.split_history(est0, self.rec.estimates[:n])[1]
        return self.rec.result(parts, saturated=saturated, outside=outside,
                               joint_limits=joint_limits, status=status, metadata=metadata)
