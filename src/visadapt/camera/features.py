"""The true image of a robot's feature points: positions, velocities and depths.

The true measurement of feature point i, attached at offset c_i to the end-effector frame:

.. math::  r_i = p_f + R_f c_i,\\quad \\dot r_i = v_f + \\omega_f \\times (r_i - p_f),\\quad
           x_i = \\frac{1}{z_i} [D r_i + b]_{1:2},\\quad
           \\dot x_i = \\frac{1}{z_i} N(x_i)\\, \\dot r_i \\quad (eqs. 1, 4)

with the frame velocity ``(v_f, omega_f)`` from ``pin.getFrameVelocity(..., LOCAL_WORLD_ALIGNED)``.
What the simulator's camera sensor (:mod:`visadapt.sim.sensors`) and the servo loop's
simulated runs (:func:`visadapt.servo.run_servo`) measure; the controller never sees it.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .._numerics.jit import compiled, kernel, numba_available

__all__ = ["FeatureMeasurement"]


class FeatureMeasurement:
    """True image points, velocities and depths of a robot's feature points.

    Reuses one ``pin.Data``; call :meth:`__call__` with the true state.
    """

    def __init__(self, robot, camera):
        self.model = robot.model
        self.data = robot.model.createData()
        self.frame_id = robot.frame_id
        self.features = np.asarray(robot.features, dtype=float)
        self.n = self.features.shape[0]
        D = camera.D
        self._D_T = D.T.copy()  # (3, 3): rows @ D^T gives [D r]
        self._D2_T = D[:2].T.copy()  # (3, 2)
        self._d3 = D[2].copy()
        self._b = camera.b.copy()
        self._lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        self._compiled = (compiled()["visadapt.camera.features"]._measure
                          if numba_available() else None)
        if self._compiled is not None:  # compile / load the kernel now, not in a control loop
            self(pin.neutral(self.model), np.zeros(self.model.nv))

    def positions(self, q) -> np.ndarray:
        """Feature positions ``(N, 3)`` in the base frame [m]."""
        pin.framesForwardKinematics(self.model, self.data, q)
        oMf = self.data.oMf[self.frame_id]
        return oMf.translation + self.features @ oMf.rotation.T

    def __call__(self, q, v) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x (2N,) [px], dx (2N,) [px/s], z (N,) [m])`` at joint state (q, v).

        Points at or behind the camera (z <= 0) give meaningless x; the caller checks z.
        """
        model, data, fid = self.model, self.data, self.frame_id
        if self._compiled is not None:  # the same arithmetic as loops, compiled
            pin.forwardKinematics(model, data, q, v)
            oMf = pin.updateFramePlacement(model, data, fid)
            vel = pin.getFrameVelocity(model, data, fid, self._lwa)
            x = np.empty(2 * self.n)
            dx = np.empty(2 * self.n)
            z = np.empty(self.n)
            self._compiled(oMf.homogeneous, vel.vector, self.features, self._D_T, self._b, x, dx, z)
            return x, dx, z
        return self._measure_numpy(q, v)

    def _measure_numpy(self, q, v) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        model, data, fid = self.model, self.data, self.frame_id
        pin.forwardKinematics(model, data, q, v)
        oMf = pin.updateFramePlacement(model, data, fid)
        vel = pin.getFrameVelocity(model, data, fid, self._lwa)
        arm = self.features @ oMf.rotation.T  # (N, 3): r_i - p_f
        r = arm + oMf.translation
        h = r @ self._D_T + self._b
        z = h[:, 2]
        x = h[:, :2] / z[:, None]
        rdot = arm @ pin.skew(vel.angular).T + vel.linear  # v + w x (r - p)
        dx = (rdot @ self._D2_T - x * (rdot @ self._d3)[:, None]) / z[:, None]
        return x.ravel(), dx.ravel(), z


@kernel
def _measure(Hf, twist, features, D_T, b, x, dx, z):
    """:meth:`FeatureMeasurement._measure_numpy` as loops: Hf (4, 4) frame placement, twist
    [v; w] (LOCAL_WORLD_ALIGNED), D_T = D^T, b; writes x, dx (2N,) and z (N,)."""
    w0, w1, w2 = twist[3], twist[4], twist[5]
    for k in range(features.shape[0]):
        c0, c1, c2 = features[k, 0], features[k, 1], features[k, 2]
        a0 = Hf[0, 0] * c0 + Hf[0, 1] * c1 + Hf[0, 2] * c2  # r - p = R c
        a1 = Hf[1, 0] * c0 + Hf[1, 1] * c1 + Hf[1, 2] * c2
        a2 = Hf[2, 0] * c0 + Hf[2, 1] * c1 + Hf[2, 2] * c2
        r0, r1, r2 = a0 + Hf[0, 3], a1 + Hf[1, 3], a2 + Hf[2, 3]
        d0 = twist[0] + (w1 * a2 - w2 * a1)  # rdot = v + w x (r - p)
        d1 = twist[1] + (w2 * a0 - w0 * a2)
        d2 = twist[2] + (w0 * a1 - w1 * a0)
        h0 = r0 * D_T[0, 0] + r1 * D_T[1, 0] + r2 * D_T[2, 0] + b[0]
        h1 = r0 * D_T[0, 1] + r1 * D_T[1, 1] + r2 * D_T[2, 1] + b[1]
        h2 = r0 * D_T[0, 2] + r1 * D_T[1, 2] + r2 * D_T[2, 2] + b[2]
        xu, xv = h0 / h2, h1 / h2
        p0 = d0 * D_T[0, 0] + d1 * D_T[1, 0] + d2 * D_T[2, 0]
        p1 = d0 * D_T[0, 1] + d1 * D_T[1, 1] + d2 * D_T[2, 1]
        p2 = d0 * D_T[0, 2] + d1 * D_T[1, 2] + d2 * D_T[2, 2]
        x[2 * k] = xu
        x[2 * k + 1] = xv
        dx[2 * k] = (p0 - xu * p2) / h2
        dx[2 * k + 1] = (p1 - xv * p2) / h2
        z[k] = h2
