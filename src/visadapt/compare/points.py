"""Several feature points: a realizable target and the least-squares methods.

:func:`pose_trajectory` is the image of the *true* arm moving along a smooth joint-space
path, so every instant of it is an image the 4 (or more) points can actually take (a
translated circle of pixels, the default target, is not: perspective moves the corners of a
marker by different amounts). The path: ``q_d(t) = q0 + a sin(2 pi t / P + phi_j)`` per
joint j with ``phi_j = 2 pi j / n`` (a = 0.1 rad, P = 6 s by default), sampled every 5 ms and
interpolated by a cubic spline (x_d, dx_d, ddx_d exact for the spline).
"""

from __future__ import annotations

import numpy as np

from ..trajectories import Trajectory


class PoseTrajectory(Trajectory):
    """``t -> (x_d, dx_d, ddx_d)`` (2N,) [px, px/s, px/s^2] from a spline of sampled images."""

    def __init__(self, times, images):
        from scipy.interpolate import CubicSpline

        self._s = CubicSpline(times, images, axis=0)
        self._d1, self._d2 = self._s.derivative(1), self._s.derivative(2)
        self.t_max = float(times[-1])
        self.size = int(np.asarray(images).shape[1])

    def __call__(self, t: float):
        t = min(max(float(t), 0.0), self.t_max)
        return self._s(t), self._d1(t), self._d2(t)


def pose_trajectory(robot, camera, q0, amplitude: float = 0.1, period: float = 6.0,
                    duration: float = 60.0, step: float = 0.005) -> PoseTrajectory:
    """The image of the true arm along ``q_d(t)`` (module docstring); amplitude [rad],
    period and duration [s] (the spline holds its end value after ``duration``)."""
    import pinocchio as pin

    q0 = np.asarray(q0, dtype=float)
    n = robot.nv
    phi = 2 * np.pi * np.arange(n) / n
    times = np.arange(0.0, duration + step / 2, step)
    imgs = []
    for t in times:
        dq = amplitude * np.sin(2 * np.pi * t / period + phi)
        q = pin.integrate(robot.model, q0, dq)
        imgs.append(camera.project(robot.feature_positions(q), check=False).ravel())
    return PoseTrajectory(times, np.array(imgs))


#: the four corners of a 12 cm square marker 10 cm in front of the tool [m]
SQUARE_MARKER = ((0.06, 0.06, 0.1), (-0.06, 0.06, 0.1), (-0.06, -0.06, 0.1), (0.06, -0.06, 0.1))
