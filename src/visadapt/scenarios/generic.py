"""Defaults that make any URDF arm run with no tuning.

:func:`arm_scenario` builds, for a user's arm: a well-conditioned start configuration, a fixed
camera looking at the workspace, a feasible desired image trajectory around the start image,
wrong initial estimates (camera intrinsics, pose, link translations, dynamics) and gains
scaled to the arm and camera (:func:`scaled_gains`).

Gain scaling (adaptation_notes.md, confirmed by our sweeps): linearising the kinematic loop
``z dDx/dt = -alpha z Dx + Y Da``, ``dDa/dt = -Gamma Y^T Dx`` gives an adaptation mode at
``omega^2 = |Y|^2 Gamma / z``; choosing ``Gamma = kappa z alpha^2 / |Y|_F^2`` places it at
``sqrt(kappa) alpha`` whatever the arm, the camera or the number of parameters. The same
reasoning on ``M ds/dt = -K s + Y_d Da_d`` gives ``Gamma_d = kappa_d K^2 / (M |Y_d|_F^2)``.
Regressor norms are taken at q(0) with the initial estimates and a typical image speed.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..camera import PinholeCamera
from ..controllers import Gains, Robustness
from ..controllers.robust import least_squares_inverse
from ..errors import InputError, InvalidParameterization
from ..linalg import right_pinv
from ..parameters import camera_generic, kinematics_generic, robot_translations
from ..regressors import image as im
from ..regressors.dynamic import DynamicRegressor
from ..regressors.image import ImageRegressor
from ..robot import RobotModel
from ..trajectories import Blend, Circle
from .base import Scenario
from .points import POSE_MIN_POINTS, needs_least_squares, pose_trajectory
from .start_pose import (  # noqa: F401  (re-exported: generic.home_configuration, ...)
    HOME,
    home_configuration,
    image_jacobian,
    position_jacobian,
    start_pose_score,
)

#: The transpose-Jacobian law's share of the scaled dynamic adaptation gain. Its adaptation
#: regressors use the measured dq (eqs. 37-38) and its feedback is weaker off the image
#: directions; with the full Gamma_d, random 37-47 px starts on the paper arm blew up within
#: 2 s (a third of it: converged, measured in sweeps).
TRANSPOSE_GAMMA_D_SHARE = 0.3


#: Speed of the one-joint states of :func:`dynamic_adaptation_gain`, as a share of the
#: typical state's largest joint speed. One joint alone at the full typical speed bounded the
#: well-excited parameters too: the any-arm table moved by up to +29 % (Kinova,
#: transpose-Jacobian 0.636 -> 0.823 px); at half of it every row stays within 10 % of the
#: previous gains' (or better) and the UR5's 1 px-noise cells still run within the limits.
JOINT_STATE_SHARE = 0.5

#: Largest ratio of one parameter's normalised gain ``Gamma_ii / b_i^2`` (b_i its physical
#: bound, :meth:`DynamicRegressor.physical_bounds`) to the median parameter's. A parameter
#: that none of the sizing states excites gets ``rate2 / ~0``: the Z1's ``link03.Ixx``
#: (regressor column 0.006 at its start pose) got 2.2e7, 3.6e6 x the median; camera noise
#: then swung its estimate by thousands of kg m^2 and the torque stop ended its 120 s runs.
#: On the Panda, UR5, xArm7, Kinova and the 3-point Panda the largest ratio is 175-723, so
#: 1e4 bounds only such an outlier and leaves every other arm's gains as they were.
GAIN_SPREAD = 1e4


def per_law_gains(gains: Gains) -> dict:
    """Per-controller overrides of scaled gains (see :data:`TRANSPOSE_GAMMA_D_SHARE`)."""
    tj = dict(gains.__dict__, Gamma_d=TRANSPOSE_GAMMA_D_SHARE * np.asarray(gains.Gamma_d))
    return {"transpose-jacobian": Gains(**tj)}


def blend_time(x0, trajectory, v_typ: float, minimum: float = 2.0) -> float:
    """Robust mode's blend from the start image point into the task: at least ``minimum`` [s]
    and never faster on average than the task's own typical speed ``v_typ`` [px/s] (a large
    initial error is then closed at task speed, not in a 2 s rush)."""
    gap = float(np.max(np.linalg.norm((np.asarray(x0) - trajectory(0.0)[0]).reshape(-1, 2), axis=1)))
    return max(minimum, gap / max(float(v_typ), 1e-9))


def reach(robot: RobotModel) -> float:
    """Sum of the chain's translation lengths [m] (an upper bound of the reach)."""
    return float(sum(np.linalg.norm(b) for b in robot_translations(robot)))


def default_camera(robot: RobotModel, q0, distance: float | None = None, fx: float = 800.0,
                   width: int = 640, height: int = 480) -> PinholeCamera:
    """A fixed camera looking at the feature points at q0 from the side, slightly above,
    at ``distance`` [m] (default 1.2 x reach, at least 1.2 m, at most 6 m), with focal
    length ``fx`` [px] and a ``width`` x ``height`` [px] image."""
    pts = robot.feature_positions(q0)
    target = pts.mean(axis=0)
    d = distance if distance is not None else float(np.clip(1.2 * reach(robot), 1.2, 6.0))
    horiz = target[:2].copy()
    if np.linalg.norm(horiz) < 1e-3:
        horiz = np.array([1.0, 0.0])
    horiz /= np.linalg.norm(horiz)
    # view from the side of the reaching direction (rotate 60 deg about z), 25 deg above
    c, s = np.cos(np.pi / 3), np.sin(np.pi / 3)
    side = np.array([c * horiz[0] - s * horiz[1], s * horiz[0] + c * horiz[1], 0.0])
    elev = np.deg2rad(25.0)
    direction = np.cos(elev) * side + np.array([0.0, 0.0, np.sin(elev)])
    eye = target + d * direction
    return PinholeCamera.look_at(eye, target, fx=fx, width=width, height=height)


def typical_regressor_norms(image: ImageRegressor, q0, x0, a_z, a_perp, v_typ):
    """(|Y_z*|_F, |Y_perp|_F, z_hat, dq_typ) at q0 for an image speed v_typ (2N,) [px/s].

    dq_typ is eq. 22's reference for that speed, or the least-squares one (truncated SVD,
    rank-revealing) when 2N exceeds the rank J*^ can have
    (:func:`visadapt.scenarios.points.needs_least_squares`)."""
    terms = image.evaluate(q0)
    J = im.J_star(terms, x0, x0, a_z, a_perp)
    z_hat = im.depth(terms, a_z)
    inverse = (least_squares_inverse(J, 1e-6, 0.0)[0] if needs_least_squares(image.robot)
               else right_pinv(J))
    dq = inverse @ (np.repeat(z_hat, 2) * v_typ)
    Yz = im.Y_z_star(terms, dq, 2 * x0, v_typ)
    Yp = im.Y_z_perp(terms, dq)
    return np.linalg.norm(Yz), np.linalg.norm(Yp), z_hat, dq


def scaled_gains(robot: RobotModel, image: ImageRegressor, dynamics, q0, x0, a_z_hat, a_perp_hat,
                 v_typ: float, alpha: float = 10.0, kappa: float = 0.1, kappa_d: float = 0.3,
                 omega_k: float | None = None, control_period: float = 0.001,
                 return_norms: bool = False, task_joint_speed: float | None = None):
    """Gains scaled to the arm and camera (module docstring).

    Args:
        v_typ: typical image speed [px/s] (e.g. the peak desired speed).
        alpha: image error gain [1/s]; kappa, kappa_d: dimensionless adaptation strengths;
        omega_k: bandwidth of the sliding loop, K = omega_k M(q0) (full matrix) [1/s];
            default ``min(100, 0.2 / control_period)`` (a zero-order-hold loop at period T
            tolerates omega_k T well below 1: 100/s at 1 kHz, 40/s at the paper's 5 ms).
        control_period: the controller's sampling period [s].
        return_norms: also return the typical norms (|Y_z*|_F, |Y_perp|_F), the reference of
            robust mode's normalised gradient.
        task_joint_speed: the task's own peak joint speed [rad/s] where the target is a
            joint-space motion (:func:`visadapt.scenarios.points.pose_trajectory`): Gamma_d
            is bounded at one moving state per joint at that speed too
            (:func:`dynamic_adaptation_gain`); None: not known (a pixel target).

    Returns:
        :class:`Gains` (and the norms with ``return_norms``).
    """
    n2 = 2 * robot.n_features
    v = np.full(n2, float(v_typ))
    nz, npp, z_hat, dq = typical_regressor_norms(image, q0, x0, a_z_hat, a_perp_hat, v)
    z = float(np.abs(z_hat).mean())
    Gz = kappa * z * alpha**2 / max(nz**2, 1e-300)
    Gp = kappa * z * alpha**2 / max(npp**2, 1e-300)
    if omega_k is None:
        omega_k = min(100.0, 0.2 / float(control_period))
    M = _gain_mass_matrix(robot, q0)
    K = omega_k * M  # M^-1 K = omega_k I at q0: the same bandwidth in every direction
    Gd = dynamic_adaptation_gain(dynamics, q0, M, dq, alpha, kappa_d * omega_k**2,
                                 task_joint_speed=task_joint_speed)
    # K1 so that the transpose feedback J*^T K1 J*^ has bandwidth omega_k at most in every
    # direction: lambda_max(M^-1 J^T K1 J) = K1 lambda_max(J M^-1 J^T) = omega_k (a light
    # wrist moving the feature would otherwise see a much stiffer loop than the ZOH allows)
    terms = image.evaluate(q0)
    J = im.J_star(terms, x0, x0, a_z_hat, a_perp_hat)
    K1 = omega_k / max(float(np.linalg.eigvalsh(J @ np.linalg.solve(M, J.T))[-1]), 1e-300)
    gains = Gains(alpha=alpha, K=K, K1=K1, Gamma_d=Gd, Gamma_z=Gz, Gamma_perp=Gp)
    return (gains, (float(nz), float(npp))) if return_norms else gains


def _gain_mass_matrix(robot: RobotModel, q0) -> np.ndarray:
    """M(q0) [kg m^2]; the identity when the URDF's inertia is unusable (then only the
    kinematic law can run: the torque laws raise NoUsableInertia, and K, K1, Gamma_d built
    from this are placeholders nobody uses)."""
    if robot.inertia_problem is not None:
        return np.eye(robot.nv)
    M = pin.crba(robot.model, robot.model.createData(), q0)
    return 0.5 * (M + M.T)


def dynamic_adaptation_gain(dynamics, q0, M, dq_typ, alpha, rate2,
                            joint_speed: float | None = None,
                            task_joint_speed: float | None = None) -> np.ndarray:
    """Diagonal Gamma_d with Y Gamma_d Y^T <= rate2 M on the diagonal at typical states.

    Linearising ``M ds/dt = -K s + Y_d Da_d``, ``dDa_d/dt = -Gamma_d Y_d^T s`` gives the
    adaptation stiffness ``S = Y_d Gamma_d Y_d^T``; ``M^-1 S`` sets the adaptation modes.
    A scalar Gamma_d would make them fast on light joints (a wrist with M_jj ~ 1e-4 kg m^2
    sees the same gain as the shoulder) and go unstable there, so each parameter gets
    ``Gamma_ii = rate2 / (p_row * max_j Y_ji^2 / M_jj)`` over a gravity-only state, the
    typical moving state and one moving state per joint (``dq = zeta = joint_speed e_j``,
    ``dzeta = alpha dq``; ``joint_speed`` [rad/s], default :data:`JOINT_STATE_SHARE` x
    ``max |dq_typ|``), p_row the most
    parameters acting on one joint; then ``S_jj <= rate2 M_jj``: modes at or below
    sqrt(kappa_d) omega_k.

    The per-joint states matter: bounded at the typical state alone, a parameter that state
    hardly excites (a wrist inertia about an axis the task barely turns) got a huge gain
    (UR5, one point: 1.7e7 on ``wrist_2_link.Izz``; with a square marker 1.2e6 on
    ``wrist_3_link.Ixx``); camera noise then excites it, its estimate runs away (0.25 ->
    3400 kg m^2 within 4 s) and the wrist torque with it (the torque stop at 10 x the limit
    ended 6 of 12 UR5 envelope cells). With them the largest UR5 entry is 5.3e3.

    ``task_joint_speed`` [rad/s] (a joint-space target, e.g. a pose trajectory): one more
    moving state per joint at that speed. Several points make the typical state a poor
    guide: the reference of a typical image speed hardly turns the wrist, a pose task does
    (UR5 with a square marker: 1.2e6 on ``wrist_3_link.Ixx``, Panda 3.4e4 on
    ``panda_link6.Izz``; the dynamic estimates burst within a second and both torque laws
    aborted on both arms, ``visadapt compare --trajectory pose``). None: no such states
    (pixel targets; every one-point default is unchanged).

    A parameter no sizing state excites is then capped at :data:`GAIN_SPREAD` x the median
    parameter's gain, both normalised by the squared physical bound (base and full
    coordinates; user coordinates have no bound and are not capped).
    """
    dq_typ = np.asarray(dq_typ, dtype=float)
    speed = (JOINT_STATE_SHARE * float(np.abs(dq_typ).max()) if joint_speed is None
             else float(joint_speed))
    states = [(np.zeros_like(dq_typ),) * 3, (dq_typ, dq_typ, alpha * dq_typ)]
    speeds = [v for v in (speed, task_joint_speed) if v is not None and v > 0]
    for v in speeds:
        for j in range(dq_typ.size):
            e = np.zeros_like(dq_typ)
            e[j] = v
            states.append((e, e, alpha * e))
    ratio = np.zeros(dynamics.p)
    p_row = 1
    mjj = np.maximum(np.diag(M), 1e-12)
    for dq, zeta, dzeta in states:
        Y = dynamics(q0, dq, zeta, dzeta)
        ratio = np.maximum(ratio, np.max(Y**2 / mjj[:, None], axis=0))
        p_row = max(p_row, int(np.max(np.count_nonzero(np.abs(Y) > 1e-12, axis=1))))
    gain = rate2 / (p_row * np.maximum(ratio, 1e-12 * max(ratio.max(), 1e-300)))
    bound = dynamics.physical_bounds() if hasattr(dynamics, "physical_bounds") else None
    if bound is not None and np.all(bound > 0):
        normalised = gain / bound**2
        gain = np.minimum(gain, GAIN_SPREAD * float(np.median(normalised)) * bound**2)
    return np.diag(gain)


def task_joint_speed(trajectory) -> float | None:
    """The peak joint speed [rad/s] a target declares (``joint_speed``, a pose trajectory;
    behind a :class:`~visadapt.trajectories.Blend` too), or None."""
    v = getattr(trajectory, "joint_speed", None)
    if v is None and hasattr(trajectory, "target"):
        v = getattr(trajectory.target, "joint_speed", None)
    return float(v) if v is not None and np.isfinite(v) and v > 0 else None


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
    intrinsics_error: float = 0.2,
    position_error: float = 0.05,
    angle_error_deg: float = 5.0,
    translation_error: float = 0.1,
    dynamics_estimate: str = "half",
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
        intrinsics_error, position_error, angle_error_deg: camera estimate errors
            (fraction, m, deg); translation_error: fraction on every link translation.
        dynamics_estimate: "half" (0.5 x true base parameters) or "zero".
        image: an :class:`ImageRegressor` (default generic camera x generic kinematics).
        gains: override the scaled gains.
        trajectory: a desired trajectory ``t -> (x_d, dx_d, ddx_d)`` instead of the default
            (robust mode still blends into it from the start image point). The default is
            the circle for one or two points and, from
            :data:`~visadapt.scenarios.points.POSE_MIN_POINTS` points on, the image of a
            rigid motion (:func:`~visadapt.scenarios.points.pose_trajectory`, ``period``).
            A target with a ``joint_speed`` [rad/s] bounds Gamma_d per joint at it too.
        robust: robust-mode options (default :class:`Robustness`, with the least-squares
            reference when 2N exceeds the rank J*^ can have:
            :func:`~visadapt.scenarios.points.needs_least_squares`).
    """
    if mode not in ("paper", "robust"):
        raise InputError(f"unknown mode '{mode}'; valid: paper, robust")
    rng = np.random.default_rng(seed)
    q0 = home_configuration(robot, seed, camera=camera) if q0 is None else np.asarray(q0, dtype=float)
    if q0.shape == (robot.nv,) and robot.nq != robot.nv:
        q0 = robot.configuration(q0)
    camera = camera or default_camera(robot, q0)
    image = image or ImageRegressor(robot, camera_generic(), kinematics_generic(robot))
    dynamics = DynamicRegressor(robot.model)
    a_z, a_perp = image.coordinates(camera)
    camera_hat = camera.perturbed(rng, intrinsics_error, position_error, angle_error_deg)
    theta = robot_translations(robot)
    theta_hat = perturbed_translations(theta, rng, translation_error)
    p_hat = _estimate(image.camera, camera_hat.H)
    t_hat = _estimate(image.kinematics, theta_hat)
    if p_hat is None:  # a declared camera structure cannot hold a wrong pose: perturb its unknowns
        camera_hat = None
    a_z_hat, a_perp_hat = image.base_values(
        p_hat if p_hat is not None else _scaled(image.camera.coordinates(camera.H), rng, intrinsics_error),
        t_hat if t_hat is not None else _scaled(image.kinematics.coordinates(theta), rng, translation_error))
    a_d = dynamics.true_parameters(robot.model)
    if dynamics_estimate not in ("half", "zero"):
        raise InputError(f"dynamics_estimate must be 'half' or 'zero', got '{dynamics_estimate}'")
    a_d_hat = 0.5 * a_d if dynamics_estimate == "half" else np.zeros_like(a_d)

    x0 = camera.project(robot.feature_positions(q0)).ravel()
    offset = radius_px if start_offset_px is None else float(start_offset_px)
    # circle through x0 + offset: centre so that x_d(0) = x0 + offset along +u (per point)
    centre = x0.reshape(-1, 2) + np.array([offset - radius_px, 0.0])
    if trajectory is None and robot.n_features >= POSE_MIN_POINTS:  # one the arm can show
        trajectory = pose_trajectory(robot, camera, q0, period=period,
                                     duration=max(60.0, float(duration)))
    if trajectory is None:
        trajectory = Circle(centre, radius_px, period)
        v_typ = 2 * np.pi * radius_px / period
    else:
        samples = np.array([trajectory(t)[1] for t in np.linspace(0.0, duration, 200)])
        v_typ = max(float(np.abs(samples).max()), 1.0)
    if mode == "robust":  # the reference starts at the current image point and blends in
        trajectory = Blend(x0, trajectory, duration=blend_time(x0, trajectory, v_typ))
    scaled, norms = scaled_gains(robot, image, dynamics, q0, x0, a_z_hat, a_perp_hat, v_typ,
                                 control_period=control_period, return_norms=True,
                                 task_joint_speed=task_joint_speed(trajectory))
    by_law = {} if gains is not None else per_law_gains(scaled)
    gains = gains or scaled
    if robust is None:
        robust = Robustness(y_ref_z=norms[0], y_ref_perp=norms[1],
                            least_squares=needs_least_squares(robot))
    return Scenario(
        name=robot.name, robot=robot, camera=camera, image=image, dynamics=dynamics,
        a_z=a_z, a_zperp=a_perp, a_d=a_d, a_z_hat0=a_z_hat, a_zperp_hat0=a_perp_hat,
        a_d_hat0=a_d_hat, trajectory=trajectory, q0=q0, dq0=np.zeros(robot.nv), gains=gains,
        gains_by_controller=by_law,
        camera_estimated=camera_hat, duration=duration, control_period=control_period,
        integrator_step=integrator_step, mode=mode, robust=robust, torque_limits=None,
    )


def configuration_for_image(robot: RobotModel, camera: PinholeCamera, x_target, q_init,
                            iterations: int = 60, tol_px: float = 0.05):
    """Joint configuration whose feature image is ``x_target`` (2N,) [px], by damped
    Gauss-Newton on the true camera model from ``q_init``, staying within joint limits.

    Returns:
        (q, residual_px): the configuration and the remaining image error norm.
    """
    from ..regressors.image import ImageRegressor as _IR  # noqa: F401  (doc link)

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
