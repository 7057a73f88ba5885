"""Several feature points: a realizable target and the least-squares methods.

:func:`pose_trajectory` is the image of the *true* arm moving along a smooth joint-space
path, so every instant of it is an image the 4 (or more) points can actually take (a
translated circle of pixels, the default target, is not: perspective moves the corners of a
marker by different amounts). The path: ``q_d(t) = q0 + a sin(2 pi t / P + phi_j)`` per
joint j with ``phi_j = 2 pi j / n`` (a = 0.1 rad, P = 6 s by default), sampled every 5 ms and
interpolated by a cubic spline (x_d, dx_d, ddx_d exact for the spline).

:func:`excited_dynamic_gain` re-bounds the scaled Gamma_d at the task's own joint speed:
:func:`visadapt.scenarios.generic.dynamic_adaptation_gain` bounds every parameter at one
moving state per joint (a parameter the typical state hardly excites once got a huge gain:
UR5 with a square marker, 1.2e6 on ``wrist_3_link.Ixx``; a pose task rotates the wrist,
excites it, and the dynamic estimates burst within a second); a pose task sets that speed
from its joint-space path instead of the typical image speed.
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
    imgs = []
    for t in times:
        dq = amplitude * np.sin(2 * np.pi * t / period + phi)
        q = pin.integrate(robot.model, q0, dq)
        imgs.append(camera.project(robot.feature_positions(q), check=False).ravel())
    traj = PoseTrajectory(times, np.array(imgs))
    traj.joint_speed = 2 * np.pi * amplitude / period
    return traj


def excited_dynamic_gain(scenario, joint_speed: float):
    """``scenario`` with Gamma_d of every law bounded also at ``joint_speed`` [rad/s].

    The rule is :func:`visadapt.scenarios.generic.dynamic_adaptation_gain` with its
    per-joint states at the task's typical joint speed (the default ``kappa_d`` of
    ``scaled_gains`` and ``omega_k = min(100, 0.2 / T)``); the new gain is the elementwise
    minimum with the scenario's, so no parameter is adapted faster than that rule allows on
    any joint. Only lowers gains; the transpose law keeps its share
    (:func:`~visadapt.scenarios.generic.per_law_gains`).
    """
    import inspect
    from dataclasses import replace

    import pinocchio as pin

    from ..scenarios.generic import dynamic_adaptation_gain, per_law_gains, scaled_gains

    sc = scenario
    kappa_d = inspect.signature(scaled_gains).parameters["kappa_d"].default
    omega_k = min(100.0, 0.2 / sc.control_period)
    M = pin.crba(sc.robot.model, sc.robot.model.createData(), sc.q0)
    M = 0.5 * (M + M.T)
    Gj = dynamic_adaptation_gain(sc.dynamics, sc.q0, M, np.zeros(sc.robot.nv), sc.gains.alpha,
                                 kappa_d * omega_k**2, joint_speed=joint_speed)
    G = np.minimum(np.diag(np.asarray(sc.gains.Gamma_d, dtype=float)), np.diag(Gj))
    gains = replace(sc.gains, Gamma_d=np.diag(G))
    return sc.with_(gains=gains, gains_by_controller=per_law_gains(gains))


#: the four corners of a 12 cm square marker 10 cm in front of the tool [m]
SQUARE_MARKER = ((0.06, 0.06, 0.1), (-0.06, 0.06, 0.1), (-0.06, -0.06, 0.1), (0.06, -0.06, 0.1))
