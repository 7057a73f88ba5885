"""Defaults that make any URDF arm run with no tuning.

:func:`arm_scenario` builds, for a user's arm: a well-conditioned start configuration, a fixed
camera looking at the workspace, a feasible desired image trajectory around the start image,
wrong initial estimates (camera intrinsics, pose, link translations, dynamics) and gains
scaled to the arm and camera (:func:`visadapt.laws.tuning.scaled_gains`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ...adaptation.parameter_sets import Tolerances, kinematic_box
from ...camera.pinhole import PinholeCamera
from ...errors import InputError, InvalidParameterization
from ...laws import Gains, Robustness
from ...laws.feature_rank import needs_least_squares
from ...laws.tuning import blend_time, per_law_gains, scaled_gains, task_joint_speed
from ...model.robot import RobotModel
from ...regressors.dynamic import DynamicRegressor
from ...regressors.image import ImageRegressor
from ...regressors.unknowns import camera_generic, kinematics_generic, robot_translations
from ...runtime.trajectories import Blend, Circle
from .base import Scenario
from .points import POSE_MIN_POINTS, pose_trajectory
from .start_pose import default_camera, home_configuration, position_jacobian


def perturbed_translations(theta: np.ndarray, rng: np.random.Generator, fraction: float) -> np.ndarray:
    """Every translation entry wrong by +-fraction (random sign)."""
    return theta * (1.0 + fraction * rng.choice([-1.0, 1.0], size=theta.shape))


def _estimate(par, wrong_value):
    """Coordinates of a wrong value in ``par``, or None if the declaration cannot hold it."""
    try:
        return par.coordinates(wrong_value)
    except InvalidParameterization:
        return None


def _scaled(p, rng, fraction):
    """Unknowns wrong by +-fraction (random sign)."""
    return p * (1.0 + fraction * rng.choice([-1.0, 1.0], size=p.shape))


@dataclass(frozen=True)
class EstimateErrors:
    """How wrong :func:`arm_scenario`'s initial estimates are.

    Attributes:
        intrinsics: relative error of the camera intrinsics (fraction).
        position: error of the camera position [m].
        angle_deg: error of the camera orientation [deg].
        translation: relative error of every link translation (fraction).
        dynamics: "half" (0.5 x the true parameters) or "zero".
        coordinates: the dynamic unknowns' coordinates
            (:class:`~visadapt.regressors.dynamic.DynamicRegressor`): "base" or "full" (10
            per body; robust mode's torque laws then keep them physically consistent,
            :mod:`visadapt.adaptation.consistency`, with Gamma_d sized over
            :func:`~visadapt.laws.tuning.sizing_configurations`, not at the start pose).
        tolerances: what robust mode declares the truth's distance from these estimates to be
            (:class:`~visadapt.adaptation.parameter_sets.Tolerances`, the kinematic
            estimates' box); None: :meth:`declared`'s default, the set the truth is in.
    """

    intrinsics: float = 0.2
    position: float = 0.05
    angle_deg: float = 5.0
    translation: float = 0.1
    dynamics: str = "half"
    coordinates: str = "base"
    tolerances: Tolerances | None = None

    def declared(self) -> Tolerances | None:
        """The tolerances robust mode declares: ``tolerances``, or
        :meth:`Tolerances.covering` these errors (the smallest set the truth is in; None for
        an intrinsics or translation error of 1 or more, which no finite set covers)."""
        if self.tolerances is not None or max(self.intrinsics, self.translation) >= 1.0:
            return self.tolerances
        return Tolerances.covering(self.intrinsics, self.position, self.angle_deg, self.translation)


def arm_scenario(
    robot: RobotModel,
    camera: PinholeCamera | None = None,
    q0=None,
    duration: float = 20.0,
    mode: str = "robust",
    seed: int = 0,
    radius_px: float = 40.0,
    period: float = 6.0,
    start_offset_px: float | None = None,
    errors: EstimateErrors = EstimateErrors(),
    image=None,
    control_period: float = 0.001,
    integrator_step: float = 0.001,
    gains: Gains | None = None,
    trajectory=None,
    robust: Robustness | None = None,
) -> Scenario:
    """A ready scenario for any arm (defaults: generic unknowns, robust mode, 1 kHz control).

    Args:
        robot: the true arm with its feature points.
        camera: the true camera (default :func:`default_camera`).
        q0: start configuration (default :func:`home_configuration`).
        radius_px, period: the desired circle around the start image point [px, s].
        start_offset_px: initial image error: the circle's start is this far from x(q0)
            (default: the radius, i.e. the circle is centred on x(q0)).
        errors: how wrong the initial estimates are (:class:`EstimateErrors`; robust mode
            bounds them by its declared tolerances' box, :func:`declared_parameter_set`).
        image: an :class:`ImageRegressor` (default generic camera x generic kinematics).
        gains: override the scaled gains.
        trajectory: a desired trajectory ``t -> (x_d, dx_d, ddx_d)`` instead of the default
            (robust mode still blends into it from the start image point). The default is
            the circle for one or two points and, from
            :data:`~visadapt.experiments.scenarios.points.POSE_MIN_POINTS` points on, the image of a
            rigid motion (:func:`~visadapt.experiments.scenarios.points.pose_trajectory`, ``period``).
            A target with a ``joint_speed`` [rad/s] bounds Gamma_d per joint at it too.
        robust: robust-mode options (default :class:`Robustness`, with the least-squares
            reference when 2N exceeds the rank J*^ can have:
            :func:`~visadapt.laws.feature_rank.needs_least_squares`).    """
    if mode not in ("paper", "robust"):
        raise InputError(f"unknown mode '{mode}'; valid: paper, robust")
    rng = np.random.default_rng(seed)
    q0 = home_configuration(robot, seed, camera=camera) if q0 is None else np.asarray(q0, dtype=float)
    if q0.shape == (robot.nv,) and robot.nq != robot.nv:
        q0 = robot.configuration(q0)
    camera = camera or default_camera(robot, q0)
    image = image or ImageRegressor(robot, camera_generic(), kinematics_generic(robot))
    dynamics = DynamicRegressor(robot.model, coordinates=errors.coordinates)
    a_z, a_perp = image.coordinates(camera)
    camera_hat, theta_hat, a_z_hat, a_perp_hat = _kinematic_estimates(robot, camera, image, rng, errors)
    a_d = dynamics.true_parameters(robot.model)
    if errors.dynamics not in ("half", "zero"):
        raise InputError(f"dynamics_estimate must be 'half' or 'zero', got '{errors.dynamics}'")
    a_d_hat = 0.5 * a_d if errors.dynamics == "half" else np.zeros_like(a_d)

    x0 = camera.project(robot.feature_positions(q0)).ravel()
    trajectory, v_typ = _desired_trajectory(robot, camera, q0, x0, duration, radius_px, period,
                                            start_offset_px, trajectory)
    box = (declared_parameter_set(robot, image, camera_hat, theta_hat, errors.declared(), trajectory,
                                  q0, min(period, duration)) if mode == "robust" else None)
    if mode == "robust":  # the reference starts at the current image point and blends in
        trajectory = Blend(x0, trajectory, duration=blend_time(x0, trajectory, v_typ))
    scaled, norms = scaled_gains(robot, image, dynamics, q0, x0, a_z_hat, a_perp_hat, v_typ,
                                 control_period=control_period, return_norms=True,
                                 task_joint_speed=task_joint_speed(trajectory))
    if robust is None:
        robust = Robustness(y_ref_z=norms[0], y_ref_perp=norms[1],
                            least_squares=needs_least_squares(robot))
    normalised = mode == "robust" and robust.normalised_transpose
    by_law, gains = ({} if gains is not None else per_law_gains(scaled, normalised)), gains or scaled
    return Scenario(
        name=robot.name, robot=robot, camera=camera, image=image, dynamics=dynamics,
        a_z=a_z, a_zperp=a_perp, a_d=a_d, a_z_hat0=a_z_hat, a_zperp_hat0=a_perp_hat,
        a_d_hat0=a_d_hat, trajectory=trajectory, q0=q0, dq0=np.zeros(robot.nv), gains=gains,
        gains_by_controller=by_law,
        camera_estimated=camera_hat, duration=duration, control_period=control_period,
        integrator_step=integrator_step, mode=mode, robust=robust, torque_limits=None,
        parameter_set=box,
    )


#: instants of the task (over one period) whose poses the start certificate checks
CERTIFIED_POSES = 4


def declared_parameter_set(robot, image, camera_hat, theta_hat, tolerances: Tolerances, task, q0,
                           horizon: float):
    """The kinematic estimates' box for the nominal ``camera_hat`` and translations
    ``theta_hat`` within ``tolerances`` (:func:`~visadapt.adaptation.parameter_sets.kinematic_box`),
    with :data:`CERTIFIED_POSES` task poses for the start certificate: at instants over
    ``horizon`` [s] of the ``task`` trajectory, the configuration where the nominal camera and
    the URDF see the target (:func:`configuration_for_image` from q0) and the target image.
    None when the estimates have no nominal camera (a declared structure that cannot hold a
    wrong pose) or the parameterisation cannot hold the nominal values."""
    if camera_hat is None or tolerances is None:
        return None
    try:
        box = kinematic_box(image, camera_hat, theta_hat, tolerances)
    except InvalidParameterization:
        return None
    poses = []
    for t in np.linspace(0.0, horizon, CERTIFIED_POSES + 1)[1:]:
        x_d = np.asarray(task(float(t))[0], dtype=float)
        q, _ = configuration_for_image(robot, camera_hat, x_d, q0)
        poses.append((q, x_d))
    return box.with_poses(poses)


def _kinematic_estimates(robot, camera, image, rng, errors: EstimateErrors):
    """``(estimated camera or None, the translations they describe, a_z_hat, a_zperp_hat)``:
    a wrong camera and wrong link translations in the image regressor's coordinates (a
    declared structure that cannot hold a wrong pose gets its unknowns perturbed instead, and
    no estimated camera)."""
    camera_hat = camera.perturbed(rng, errors.intrinsics, errors.position, errors.angle_deg)
    theta = robot_translations(robot)
    theta_hat = perturbed_translations(theta, rng, errors.translation)
    p_hat = _estimate(image.camera, camera_hat.H)
    t_hat = _estimate(image.kinematics, theta_hat)
    if p_hat is None:  # a declared camera structure cannot hold a wrong pose: perturb its unknowns
        camera_hat = None
    p_hat = p_hat if p_hat is not None else _scaled(image.camera.coordinates(camera.H), rng,
                                                     errors.intrinsics)
    t_hat = t_hat if t_hat is not None else _scaled(image.kinematics.coordinates(theta), rng,
                                                     errors.translation)
    a_z_hat, a_perp_hat = image.base_values(p_hat, t_hat)
    return camera_hat, image.kinematics.value(t_hat), a_z_hat, a_perp_hat


def _desired_trajectory(robot, camera, q0, x0, duration, radius_px, period, start_offset_px,
                        trajectory):
    """``(task trajectory, typical image speed [px/s])``: the one given, else the circle
    around x0 (one or two points) or the image of a rigid motion (more)."""
    offset = radius_px if start_offset_px is None else float(start_offset_px)
    # circle through x0 + offset: centre so that x_d(0) = x0 + offset along +u (per point)
    centre = x0.reshape(-1, 2) + np.array([offset - radius_px, 0.0])
    if trajectory is None and robot.n_features >= POSE_MIN_POINTS:  # one the arm can show
        trajectory = pose_trajectory(robot, camera, q0, period=period,
                                     duration=max(60.0, float(duration)))
    if trajectory is None:
        return Circle(centre, radius_px, period), 2 * np.pi * radius_px / period
    samples = np.array([trajectory(t)[1] for t in np.linspace(0.0, duration, 200)])
    return trajectory, max(float(np.abs(samples).max()), 1.0)


def configuration_for_image(robot: RobotModel, camera: PinholeCamera, x_target, q_init,
                            iterations: int = 60, tol_px: float = 0.05):
    """Joint configuration whose feature image is ``x_target`` (2N,) [px], by damped
    Gauss-Newton on the true camera model from ``q_init``, staying within joint limits.

    Returns:
        (q, residual_px): the configuration and the remaining image error norm.
    """
    model = robot.model
    data = model.createData()
    q = np.asarray(q_init, dtype=float).copy()
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    bounded = np.array([model.joints[j].nq == model.joints[j].nv for j in range(1, model.njoints)
                        for _ in range(model.joints[j].nq)])
    x_target = np.asarray(x_target, dtype=float)
    resid = np.inf
    for _ in range(iterations):
        pts = robot.feature_positions(q, data)
        x = camera.project(pts, check=False).ravel()
        e = x_target - x
        resid = float(np.linalg.norm(e))
        if resid < tol_px:
            break
        Jr = position_jacobian(robot, q, data)
        z = camera.depth(pts)
        rows = [camera.interaction_matrix(x[2 * k:2 * k + 2]) @ Jr[3 * k:3 * k + 3] / z[k]
                for k in range(robot.n_features)]
        J = np.vstack(rows)
        lam = 1e-3 * np.linalg.norm(J) ** 2 + 1e-9
        step = J.T @ np.linalg.solve(J @ J.T + lam * np.eye(J.shape[0]), e)
        step *= min(1.0, 0.3 / max(np.abs(step).max(), 1e-12))  # at most 0.3 rad per iteration
        q = pin.integrate(model, q, step)
        q = np.where(bounded & np.isfinite(lo) & np.isfinite(hi), np.clip(q, lo, hi), q)
    return q, resid
