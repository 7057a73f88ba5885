"""The servo loop's log: one row per update, saved in the simulator's format.

:class:`ServoLog` keeps each update as one row of a float table in blocks (one
``np.concatenate`` into the row per update: cheap inside a control loop; when a block is full
the next one, twice as large, is allocated: nothing recorded is ever copied while the loop
runs), and turns the rows into the simulator's :class:`~visadapt.runtime.recorder.Recorder` and
:class:`~visadapt.sim.SimulationResult` on demand (``save(folder)`` writes the usual
``summary.json`` and ``result.npz``). Times are since the loop's start [s]. On a real robot
the true image is unknown: ``x`` is then the measurement the controller used (and ``z`` is
NaN), unless a simulation gives the truth with :meth:`ServoLog.truth`; the summary's
``judged_on`` says which ("true image" / "measured image").
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from ..runtime.recorder import Recorder, joint_limit_violation, outside_image

__all__ = ["ServoLog", "log_result", "judged_status"]


class ServoLog:
    """Growing per-update records.

    Args:
        nq, nv, n_points, n_estimates: sizes; torque: whether commands are torques.
        capacity: initial number of rows.
    """

    def __init__(self, nq: int, nv: int, n_points: int, n_estimates: int, torque: bool,
                 capacity: int = 4096, compiled: bool = False):
        m = 2 * n_points
        # columns: t | q dq estimates x_meas dx_meas x_d dx_d command sent z_hat s | sigma damped
        widths = (("q", nq), ("dq", nv), ("estimates", n_estimates), ("x_meas", m),
                  ("dx_meas", m), ("x_d", m), ("dx_d", m), ("command", nv), ("sent", nv),
                  ("z_hat", n_points), ("s", nv))
        self.columns, start = {}, 1
        for name, w in widths:
            self.columns[name] = slice(start, start + w)
            start += w
        self._body = slice(1, start)
        self._sigma, self._damped = start, start + 1
        self.width = start + 2
        self.truth_width = 2 * m + n_points  # x, dx, z
        self.sizes = (nq, nv, n_points, n_estimates, torque)
        self._blocks = []  # (first row, table block, truth block or None)
        self._capacity = int(capacity)
        self._new_block(0)
        self.rows = 0
        self.has_truth = False
        self.truth_rows = 0  # calls of truth() (the summary's cache key, with rows)
        # the compiled row copy (:mod:`.log_row`; None: numpy's concatenate)
        self._write = _compiled_row() if compiled else None

    def _new_block(self, first: int) -> None:
        size = self._capacity if not self._blocks else 2 * self._blocks[-1][1].shape[0]
        self._blocks.append((first, np.empty((size, self.width)), None))
        self._first, self._block, self._end = first, self._blocks[-1][1], first + size

    def row(self, t_rel: float, q, dq, estimates, x, dx, x_d, dx_d, command, res, applied):
        """Record one update at ``t_rel`` [s] since the start: joint state, the estimates the
        step used, the measurement it was given, the target, its command and diagnostics and
        the command sent (after clipping; ``tau_applied`` for torques, while a velocity
        command is recorded as computed, ``dq_cmd``)."""
        k = self.rows
        if k >= self._end:
            self._new_block(k)
        r = self._block[k - self._first]
        if self._write is not None:
            try:  # (the same values: a copy; -1: sizes that do not fill the row)
                if self._write(r, t_rel, q, dq, estimates, x, dx, x_d, dx_d, command, applied,
                               res.z_hat, res.s, res.sigma_min, res.damped) > 0:
                    self.rows = k + 1
                    return
            except TypeError:  # arrays or values of types it was not compiled for: numpy
                self._write = None
        np.concatenate((q, dq, estimates, x, dx, x_d, dx_d, command, applied, res.z_hat, res.s),
                       out=r[self._body])
        r[0] = t_rel
        r[self._sigma] = res.sigma_min
        r[self._damped] = res.damped
        self.rows = k + 1

    def truth(self, x, dx, z) -> None:
        """The true image x [px], dx [px/s] and depths z [m] of the latest row (simulation)."""
        k = self.rows - 1
        first, block, true = self._blocks[-1]
        if true is None:  # (NaN for the rows without)
            true = np.full((block.shape[0], self.truth_width), np.nan)
            self._blocks[-1] = (first, block, true)
        np.concatenate((x, dx, z), out=true[k - first])
        self.has_truth = True
        self.truth_rows += 1

    @property
    def table(self) -> np.ndarray:
        """The rows recorded so far (rows, width) (a new array)."""
        n = self.rows
        return np.concatenate([b[: max(min(n - f, b.shape[0]), 0)] for f, b, _ in self._blocks])

    @property
    def true(self) -> np.ndarray:
        """The truth of the rows recorded so far (rows, truth width), NaN where not given."""
        n, parts = self.rows, []
        for f, b, tr in self._blocks:
            rows = max(min(n - f, b.shape[0]), 0)
            parts.append(tr[:rows] if tr is not None else np.full((rows, self.truth_width), np.nan))
        return np.concatenate(parts)

    def recorder(self) -> Recorder:
        """The rows as the simulator's :class:`~visadapt.runtime.recorder.Recorder`."""
        nq, nv, N, ne, torque = self.sizes
        n = self.rows
        rec = Recorder(n, 0.0, nq, nv, N, ne, torque=torque)
        tab, c = self.table, self.columns
        rec.t = tab[:, 0].copy()
        for name in ("q", "dq", "estimates", "x_meas", "dx_meas", "x_d", "dx_d", "z_hat", "s"):
            getattr(rec, name)[:] = tab[:, c[name]]
        rec.commands[:] = tab[:, c["command"]]
        if torque:
            rec.tau_applied[:] = tab[:, c["sent"]]
        rec.sigma_min[:] = tab[:, self._sigma]
        rec.damped[:] = tab[:, self._damped] > 0.5
        m = 2 * N
        if self.has_truth:
            true = self.true
            rec.x[:], rec.dx[:], rec.z[:] = true[:, :m], true[:, m:2 * m], true[:, 2 * m:]
        else:
            rec.x[:], rec.dx[:] = rec.x_meas, rec.dx_meas
        rec.last = n - 1
        return rec


def _compiled_row():
    """The compiled :func:`~.log_row.write_row` (loaded by the servo loop's warm-up)."""
    from .._numerics.jit import compiled

    return compiled()["visadapt.servo.log_row"].write_row


def counters(servo) -> dict:
    """A :class:`~visadapt.servo.ServoLoop`'s counters: frames received, missed, out of
    order (captured before the previous good frame: skipped), stale control instants,
    clipped updates; with the supervisor, outlier frames dropped and limited updates."""
    f = servo.frames
    return {"updates": getattr(servo, "updates", 0), "frames": f.frames,
            "missed_frames": f.missed, "out_of_order_frames": f.out_of_order,
            "stale_steps": f.stale_steps,
            "clipped_updates": getattr(servo, "clipped_updates", 0),
            **(servo.safety.counters() if servo.safety is not None else {})}


def log_result(servo, checked: bool = False):
    """A started :class:`~visadapt.servo.ServoLoop`'s log as a
    :class:`~visadapt.sim.SimulationResult` (its metadata: the loop's law, robot,
    timing, limits and counters); ``checked``: InputError without a log or a row."""
    if checked and (servo.log is None or not servo._started or servo.log.rows == 0):
        raise InputError("no log: the loop was built with record=False or has not been "
                         "updated since start()")
    log, robot = servo.log, servo.robot
    rec = log.recorder()
    n = log.rows
    meta = {
        "controller": servo.port.name, "robot": getattr(robot, "name", "robot"),
        "command_kind": servo.command_kind, "mode": "servo", "law_mode": servo.setup.mode,
        "duration_s": float(rec.t[n - 1]), "control_period_s": servo.control_period,
        "integrator_step_s": float("nan"), "wall_time_s": servo.wall,
        "n_features": robot.n_features, "nq": robot.nq, "nv": robot.nv,
        "joint_names": list(robot.joint_names), "start_time_s": servo.t0,
        "truth": log.has_truth,
        "limits": [None if not math.isfinite(v) else float(v) for v in servo.limits],
        "task_initial_error_px": _task_error(servo, rec.x[0]),
        "estimate_sizes": [0 if p is None else int(np.size(p))
                           for p in servo.controller.split_estimates(servo.est0)],
        **servo.counters(),
    }
    outside = (outside_image(servo.camera, rec.x, robot.n_features) if log.has_truth
               else np.zeros((n, robot.n_features), dtype=bool))
    parts = servo.port.split_history(servo.est0, rec.estimates)[1]
    return rec.result(parts, saturated=np.abs(rec.commands) > servo.limits, outside=outside,
                      joint_limits=joint_limit_violation(robot.model, rec.q),
                      status=servo.run_status, metadata=meta)


def _task_error(servo, x0) -> float:
    """|x(0) - task(0)| [px]: the first row's image against the task target (robust mode:
    behind the blend, which starts at the measured image)."""
    task = servo.task if servo.task is not None else servo.target
    return float(np.linalg.norm(x0 - np.asarray(task(0.0)[0], dtype=float)))


def judged_status(servo) -> str:
    """:attr:`ServoLoop.status <visadapt.servo.ServoLoop.status>`: the status of the log's
    summary (:meth:`~visadapt.sim.SimulationResult.summary`, the one judge; cached
    per log length and truth rows). Without a log: "not started" before the start, the
    abort's status after one, else "not judged: ..." (``record=False``, or no update yet)."""
    run = servo.run_status
    log = servo.log if servo._started else None
    if log is None or log.rows == 0:
        if run != "ok":
            return run
        if not servo._started:
            return run  # "not started"
        return ("not judged: record=False keeps no log" if log is None
                else "not judged: no update yet")
    key = (log.rows, log.truth_rows, run)
    if servo._judged is None or servo._judged[0] != key:
        servo._judged = (key, log_result(servo).summary()["status"])
    return servo._judged[1]
