"""Several feature points: a target the arm can show (which reference the law can use:
:mod:`visadapt.laws.feature_rank`).

**A realizable target.** :func:`pose_trajectory` is the image of the *true* arm moving along
a smooth joint-space path, so every instant of it is an image the points can actually take
(a translated pixel circle, the one-point default, is not: perspective moves the corners of
a marker by different amounts). The path: ``q_d(t) = q0 + a sin(2 pi t / P + phi_j)`` per
joint j with ``phi_j = 2 pi j / n`` (a = 0.1 rad, P = 6 s by default), sampled every 5 ms and
interpolated by a cubic spline (x_d, dx_d, ddx_d exact for the spline). Its peak joint
speed ``2 pi a / P`` [rad/s] (``joint_speed``) sizes the per-joint bound of the dynamic
adaptation gain (:func:`visadapt.laws.tuning.dynamic_adaptation_gain`). The default
target for N >= :data:`POSE_MIN_POINTS` points.
"""

from __future__ import annotations

import numpy as np

from ...errors import InputError
from ...runtime.trajectories import Trajectory

#: from this many points on, the default target is :func:`pose_trajectory`
POSE_MIN_POINTS = 3

#: ``--features N``: markers on a plate on the end effector, up to 15 cm apart (closer points
#: leave J*^ of a multi-point pattern badly conditioned) [m]
AUTOMATIC_POINTS = ((0.0, 0.0, 0.1), (0.15, 0.0, 0.05), (0.0, 0.15, 0.0), (-0.15, 0.0, 0.05),
                    (0.0, -0.15, 0.0), (0.1, 0.1, 0.1), (-0.1, -0.1, 0.1), (0.0, 0.0, -0.05))


class PoseTrajectory(Trajectory):
    """``t -> (x_d, dx_d, ddx_d)`` (2N,) [px, px/s, px/s^2] from a spline of sampled images."""

    def __init__(self, times, images):
        from scipy.interpolate import CubicSpline

        self._s = CubicSpline(times, images, axis=0)
        self._d1, self._d2 = self._s.derivative(1), self._s.derivative(2)
        self.t_max = float(times[-1])
        self.size = int(np.asarray(images).shape[1])
        self.joint_speed = float("nan")  # peak joint speed of the path [rad/s], if known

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
    data = robot.model.createData()
    imgs = []
    for t in times:
        dq = amplitude * np.sin(2 * np.pi * t / period + phi)
        q = pin.integrate(robot.model, q0, dq)
        imgs.append(camera.project(robot.feature_positions(q, data), check=False).ravel())
    traj = PoseTrajectory(times, np.array(imgs))
    traj.joint_speed = 2 * np.pi * amplitude / period
    return traj


def feature_points(text: str) -> list[list[float]]:
    """The feature points of a ``--features`` value: ``'N'`` (N points spread on the end
    effector) or ``'x,y,z;x,y,z'`` offsets [m].

    Raises:
        InputError: neither form, N < 1 or above the automatic layout, an offset not 3 numbers.
    """
    if ";" not in text and "," not in text:
        try:
            n = int(text)
        except ValueError as exc:
            raise InputError(f"--features: expected N or 'x,y,z;...', got '{text}'") from exc
        if n < 1:
            raise InputError("--features: N must be >= 1")
        if n > len(AUTOMATIC_POINTS):
            raise InputError(f"--features: at most {len(AUTOMATIC_POINTS)} automatic points; give offsets")
        return [list(p) for p in AUTOMATIC_POINTS[:n]]
    points = []
    for part in (p for p in text.split(";") if p.strip()):
        try:
            vals = [float(v) for v in part.replace(" ", "").split(",") if v]
        except ValueError as exc:
            raise InputError(f"--features: expected comma-separated numbers, got '{part}'") from exc
        if len(vals) != 3:
            raise InputError(f"--features: expected 3 comma-separated numbers, got {len(vals)}")
        points.append(vals)
    return points
