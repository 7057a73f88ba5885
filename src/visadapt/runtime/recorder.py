"""The record phase: one preallocated row per control instant, then a SimulationResult.

Rows are written phase by phase as the loop produces them (state, true measurement, delivered
measurement, controller output, applied command), so a run that aborts part-way through an
instant keeps what that instant produced before the abort and NaN for the rest.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .result import SimulationResult

__all__ = ["Recorder", "joint_limit_violation", "outside_image"]


class Recorder:
    """Preallocated records of a run of ``n_rows`` control instants ``0, T, ..., (n_rows-1) T``.

    Args:
        n_rows: number of control instants.
        period: control (recording) period T [s].
        nq, nv: configuration and velocity sizes.
        n_points: number of feature points N.
        n_estimates: size of the controller's estimate vector.
        torque: whether commands are torques (recorded in ``tau``; else in ``dq_cmd``).

    Attributes:
        last: the latest instant written (-1 before the first).
    """

    def __init__(self, n_rows: int, period: float, nq: int, nv: int, n_points: int,
                 n_estimates: int, torque: bool):
        R, size, nan = n_rows, 2 * n_points, np.nan
        self.t = np.arange(R) * period
        self.q = np.full((R, nq), nan)
        self.dq = np.full((R, nv), nan)
        self.tau = np.full((R, nv), nan)
        self.tau_applied = np.full((R, nv), nan)
        self.dq_cmd = np.full((R, nv), nan)
        self.x = np.full((R, size), nan)
        self.dx = np.full((R, size), nan)
        self.x_meas = np.full((R, size), nan)
        self.dx_meas = np.full((R, size), nan)
        self.x_d = np.full((R, size), nan)
        self.dx_d = np.full((R, size), nan)
        self.z = np.full((R, n_points), nan)
        self.z_hat = np.full((R, n_points), nan)
        self.estimates = np.full((R, n_estimates), nan)
        self.sigma_min = np.full(R, nan)
        self.s = np.full((R, nv), nan)
        self.damped = np.zeros(R, dtype=bool)
        self.torque = torque
        self.commands = self.tau if torque else self.dq_cmd
        self.last = -1

    def state(self, k: int, q, dq, estimates) -> None:
        """Instant k's joint state q [rad], dq [rad/s] and the estimates."""
        self.last = k
        self.q[k] = q
        self.dq[k] = dq
        self.estimates[k] = estimates

    def measurement(self, k: int, x, dx, z, x_d, dx_d) -> None:
        """The true image x [px], dx [px/s], depths z [m] and the target x_d, dx_d."""
        self.x[k] = x
        self.dx[k] = dx
        self.z[k] = z
        self.x_d[k] = x_d
        self.dx_d[k] = dx_d

    def delivered(self, k: int, x_meas, dx_meas) -> None:
        """What the camera delivered to the controller [px, px/s]."""
        self.x_meas[k] = x_meas
        self.dx_meas[k] = dx_meas

    def output(self, k: int, command, res) -> None:
        """The controller's command [N m or rad/s] and diagnostics (a ``StepResult``)."""
        self.commands[k] = command
        self.z_hat[k] = res.z_hat
        self.sigma_min[k] = res.sigma_min
        self.s[k] = res.s
        self.damped[k] = res.damped

    def applied(self, k: int, command) -> None:
        """The command the plant applied (recorded for torques: ``tau_applied`` [N m])."""
        if self.torque:
            self.tau_applied[k] = command

    def result(self, estimate_parts, saturated, outside, joint_limits, status: str,
               metadata: dict) -> SimulationResult:
        """The recorded rows ``0 .. last`` as a :class:`SimulationResult`.

        Args:
            estimate_parts: ``(a_d, a_z, a_zperp)`` histories, each ``(n, size)``.
            saturated, outside, joint_limits: the per-row flags (see :class:`SimulationResult`).
        """
        n = self.last + 1
        a_d, a_z, a_zp = estimate_parts
        rows = {name: getattr(self, name)[:n] for name in (
            "t", "q", "dq", "tau", "tau_applied", "dq_cmd", "x", "dx", "x_meas", "dx_meas",
            "x_d", "dx_d", "z", "z_hat", "estimates", "sigma_min", "s", "damped")}
        return SimulationResult(
            **rows, a_d_hat=a_d, a_z_hat=a_z, a_zperp_hat=a_zp, saturated=saturated,
            outside_image=outside, joint_limit_violation=joint_limits, status=status,
            metadata=metadata,
        )


def outside_image(camera, x: np.ndarray, n_points: int) -> np.ndarray:
    """Per row and point ``(n, N)``: a finite image point of ``x`` ``(n, 2N)`` [px] outside
    the camera's ``width x height`` (all False for a camera without a size)."""
    n = x.shape[0]
    if camera.width is None or camera.height is None:
        return np.zeros((n, n_points), dtype=bool)
    pts = x.reshape(n, n_points, 2)
    with np.errstate(invalid="ignore"):
        inside = ((pts[..., 0] >= 0) & (pts[..., 0] <= camera.width)
                  & (pts[..., 1] >= 0) & (pts[..., 1] <= camera.height))
    return ~inside & np.isfinite(pts).all(axis=-1)


def _joint_limit_index(model: pin.Model):
    """q indices and bounds of the 1-to-1 (nq == nv) joints with finite position limits."""
    idx = []
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nq == jm.nv:
            idx.extend(range(jm.idx_q, jm.idx_q + jm.nq))
    idx = np.asarray(idx, dtype=int)
    lo = np.asarray(model.lowerPositionLimit, dtype=float)[idx]
    hi = np.asarray(model.upperPositionLimit, dtype=float)[idx]
    keep = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
    return idx[keep], lo[keep], hi[keep]


def joint_limit_violation(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """Per row of ``q`` ``(n, nq)`` [rad]: whether a bounded joint is beyond its position
    limits."""
    jidx, jlo, jhi = _joint_limit_index(model)
    if not jidx.size:
        return np.zeros(q.shape[0], dtype=bool)
    qq = q[:, jidx]
    return np.any((qq < jlo) | (qq > jhi), axis=1)
