"""The ``[trajectory]`` table of a scenario file (:mod:`.config`): its values checked, and the
desired image trajectory they describe."""

from __future__ import annotations

import numpy as np

from ...camera.pinhole import PinholeCamera
from ...errors import InputError, ScenarioError
from ...model.robot import RobotModel
from ...runtime.trajectories import Circle, Ellipse, MinimumJerk, PaperCircle
from .fields import _choice, _num, _vec
from .points import POSE_MIN_POINTS, pose_trajectory


def trajectory_table(traj_t, robot: RobotModel, camera: PinholeCamera, q0, duration: float):
    """``(trajectory, radius [px], period [s], start offset [px])`` of the [trajectory] table; the
    trajectory is None where :func:`arm_scenario`'s default applies ("auto", a one-point
    circle)."""
    ttype = _choice(traj_t, "trajectory", "type",
                    ("auto", "circle", "ellipse", "minimum-jerk", "paper", "pose"), "auto")
    x0 = camera.project(robot.feature_positions(q0), check=False).ravel()
    radius = _num(traj_t, "trajectory", "radius", 40.0, positive=True)
    period = _num(traj_t, "trajectory", "period", 6.0, positive=True)
    offset = _num(traj_t, "trajectory", "start_offset", radius)
    center = _center(traj_t, 2 * robot.n_features)
    try:
        return _build_trajectory(ttype, traj_t, robot, camera, q0, duration, x0, radius,
                                 period, offset, center), radius, period, offset
    except ScenarioError:
        raise
    except InputError as exc:
        raise ScenarioError("trajectory", str(exc)) from None


def _center(traj_t, n2: int):
    """``trajectory.center``: one image point for every feature, or all of them (2N,)."""
    center = _vec(traj_t, "trajectory", "center", None)
    if center is not None and center.shape not in ((2,), (n2,)):
        raise ScenarioError("trajectory.center", f"must have {' or '.join(sorted({'2', str(n2)}))} "
                                                 f"numbers [px], got {center.size}")
    if center is not None:
        center = np.tile(center, n2 // 2) if center.size == 2 else center
    return center


def _build_trajectory(ttype, traj_t, robot, camera, q0, duration, x0, radius, period, offset,
                      center):
    """The trajectory of type ``ttype`` from the checked [trajectory] values (None: the
    scenario's default)."""
    n_points = robot.n_features
    if ttype == "paper":
        return PaperCircle()
    if ttype == "ellipse":
        radii = _vec(traj_t, "trajectory", "radii", 2, np.array([radius, radius]))
        c = center if center is not None else x0 + np.tile([offset - radii[0], 0.0], n_points)
        return Ellipse(c.reshape(-1, 2), radii, period)
    if ttype == "minimum-jerk":
        goal = _vec(traj_t, "trajectory", "goal", 2 * n_points)
        if goal is None:
            raise ScenarioError("trajectory.goal", "required for type 'minimum-jerk'", "[u, v, ...] in px")
        return MinimumJerk(x0, goal, _num(traj_t, "trajectory", "duration", 3.0, positive=True))
    if ttype == "pose":
        return pose_trajectory(
            robot, camera, q0, period=period, duration=max(60.0, duration),
            amplitude=_num(traj_t, "trajectory", "amplitude", 0.1, positive=True, hi=1.0))
    if center is not None or (ttype == "circle" and n_points >= POSE_MIN_POINTS):
        # (otherwise, "auto" or a one-point circle: arm_scenario's default)
        c = center if center is not None else x0 + np.tile([offset - radius, 0.0], n_points)
        return Circle(c.reshape(-1, 2), radius, period)
    return None
