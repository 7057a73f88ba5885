"""Gains scaled to the arm and camera, so that any URDF arm runs with no hand tuning.

Gain scaling (chosen by the random-start sweeps of docs/envelope.md): linearising the kinematic loop
``z dDx/dt = -alpha z Dx + Y Da``, ``dDa/dt = -Gamma Y^T Dx`` gives an adaptation mode at
``omega^2 = |Y|^2 Gamma / z``; choosing ``Gamma = kappa z alpha^2 / |Y|_F^2`` places it at
``sqrt(kappa) alpha`` whatever the arm, the camera or the number of parameters. The same
reasoning on ``M ds/dt = -K s + Y_d Da_d`` gives ``Gamma_d = kappa_d K^2 / (M |Y_d|_F^2)``.
Regressor norms are taken at q(0) with the initial estimates and a typical image speed.
Proof status: Theorem 1 holds for any constant positive definite gains, so the scaling keeps
it (``docs/robust.md``, the Gamma_d bound).
Used by the scenarios (:mod:`visadapt.experiments.scenarios.generic`) and by the servo loop on
a real arm (:class:`visadapt.servo.LawSetup`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .._numerics.rank import right_pinv
from ..model.robot import RobotModel
from ..regressors import image as im
from ..regressors.image import ImageRegressor
from .feature_rank import needs_least_squares
from .gains import Gains
from .robust import RANK_RCOND, least_squares_inverse

#: The transpose-Jacobian law's share of the scaled dynamic adaptation gain. Its adaptation
#: regressors use the measured dq (eqs. 37-38) and its feedback is weaker off the image
#: directions; with the full Gamma_d, random 37-47 px starts on the paper arm blew up within
#: 2 s (a third of it: converged, measured in sweeps). Only with eq. 35's scalar K1
#: (``Robustness(normalised_transpose=False)``); robust mode's Gram-normalised gain gets the
#: full Gamma_d (:func:`per_law_gains`).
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

#: Configurations :func:`dynamic_adaptation_gain` is sized over in full coordinates: this
#: many seeded random configurations within the joint limits (:func:`sizing_configurations`),
#: not the start pose. Sized at the start pose alone one parameter's gain differed by up to
#: 5.1e4 x between six starts of the Panda and 1.5e4 x of the Z1; sized over these, by at
#: most 27 x and 38 x, what is left being the task's joint speed at the start (``docs/robust.md``,
#: "Gamma_d from the arm, not from the start pose").
SIZING_POSES = 16


def sizing_configurations(robot: RobotModel, n: int = SIZING_POSES, seed: int = 0) -> list:
    """``n`` seeded random configurations (nq,) within ``robot``'s joint limits (and
    within +-pi [rad]): where the dynamic adaptation gain is sized."""
    rng = np.random.default_rng(seed)
    return [robot.random_configuration(rng) for _ in range(n)]


def per_law_gains(gains: Gains, normalised_transpose: bool = False) -> dict:
    """Per-controller overrides of scaled gains (see :data:`TRANSPOSE_GAMMA_D_SHARE`).

    ``normalised_transpose``: the transpose law runs with the Gram-normalised K1 (robust mode,
    :func:`~visadapt.laws.torque.normalised_transpose_feedback`): its feedback then has the
    bandwidth omega_k of K in every direction J*^ sees and the null-space damping K's on the
    dynamically consistent null space (:func:`~visadapt.laws.torque.null_space_damping`):
    together K, the inverse-Jacobian law's sliding loop, for which Gamma_d is sized; so it
    gets the full Gamma_d, no override (Panda, marker corners, true image at 30 Hz, one frame
    late: RMS last 5 s 1.45 px with the share, 0.98 px without, ``docs/vision.md``)."""
    if normalised_transpose:
        return {}
    tj = dict(gains.__dict__, Gamma_d=TRANSPOSE_GAMMA_D_SHARE * np.asarray(gains.Gamma_d))
    return {"transpose-jacobian": Gains(**tj)}


def blend_time(x0, trajectory, v_typ: float, minimum: float = 2.0) -> float:
    """Robust mode's blend from the start image point into the task: at least ``minimum`` [s]
    and never faster on average than the task's own typical speed ``v_typ`` [px/s] (a large
    initial error is then closed at task speed, not in a 2 s rush)."""
    gap = float(np.max(np.linalg.norm((np.asarray(x0) - trajectory(0.0)[0]).reshape(-1, 2), axis=1)))
    return max(minimum, gap / max(float(v_typ), 1e-9))


def typical_regressor_norms(image: ImageRegressor, q0, x0, a_z, a_perp, v_typ):
    """(|Y_z*|_F, |Y_perp|_F, z_hat, dq_typ) at q0 for an image speed v_typ (2N,) [px/s].

    dq_typ is eq. 22's reference for that speed, or the least-squares one (truncated SVD,
    rank-revealing) when 2N exceeds the rank J*^ can have
    (:func:`visadapt.laws.feature_rank.needs_least_squares`)."""
    terms = image.evaluate(q0)
    J = im.J_star(terms, x0, x0, a_z, a_perp)
    z_hat = im.depth(terms, a_z)
    inverse = (least_squares_inverse(J, RANK_RCOND, 0.0)[0] if needs_least_squares(image.robot)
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
            joint-space motion (:func:`visadapt.experiments.scenarios.points.pose_trajectory`): Gamma_d
            is bounded at one moving state per joint at that speed too
            (:func:`dynamic_adaptation_gain`); None: not known (a pixel target).

    Returns:
        :class:`Gains` (and the norms with ``return_norms``).
    """
    n2 = 2 * robot.n_features
    dx_typ = np.full(n2, float(v_typ))  # a typical image velocity [px/s]
    nz, npp, z_hat, dq = typical_regressor_norms(image, q0, x0, a_z_hat, a_perp_hat, dx_typ)
    z = float(np.abs(z_hat).mean())
    Gz = kappa * z * alpha**2 / max(nz**2, 1e-300)
    Gp = kappa * z * alpha**2 / max(npp**2, 1e-300)
    if omega_k is None:
        omega_k = min(100.0, 0.2 / float(control_period))
    M = _gain_mass_matrix(robot, q0)
    K = omega_k * M  # M^-1 K = omega_k I at q0: the same bandwidth in every direction
    poses = None  # full coordinates: sized over the workspace, the same for every start
    if getattr(dynamics, "coordinates", None) == "full" and robot.inertia_problem is None:
        poses = [(q, _gain_mass_matrix(robot, q)) for q in sizing_configurations(robot)]
    Gd = dynamic_adaptation_gain(dynamics, q0, M, dq, alpha, kappa_d * omega_k**2,
                                 task_joint_speed=task_joint_speed, poses=poses)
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
                            task_joint_speed: float | None = None,
                            poses: list | None = None) -> np.ndarray:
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

    ``poses``: ``[(q, M(q)), ...]`` to size over instead of ``(q0, M)``
    (:func:`sizing_configurations`: the same gain for every start); the states above are
    taken at each of them, ``S_jj <= rate2 M_jj(q)`` at each.
    """
    dq_typ = np.asarray(dq_typ, dtype=float)
    speed = (JOINT_STATE_SHARE * float(np.abs(dq_typ).max()) if joint_speed is None
             else float(joint_speed))
    states = [(np.zeros_like(dq_typ),) * 3, (dq_typ, dq_typ, alpha * dq_typ)]
    speeds = [w for w in (speed, task_joint_speed) if w is not None and w > 0]
    for w in speeds:  # joint speeds [rad/s]
        for j in range(dq_typ.size):
            e = np.zeros_like(dq_typ)
            e[j] = w
            states.append((e, e, alpha * e))
    ratio = np.zeros(dynamics.p)
    p_row = 1
    for q, Mq in poses or [(q0, M)]:
        mjj = np.maximum(np.diag(Mq), 1e-12)
        for dq, zeta, dzeta in states:
            Y = dynamics(q, dq, zeta, dzeta)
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
    behind a :class:`~visadapt.runtime.trajectories.Blend` too), or None."""
    w = getattr(trajectory, "joint_speed", None)
    if w is None and hasattr(trajectory, "target"):
        w = getattr(trajectory.target, "joint_speed", None)
    return float(w) if w is not None and np.isfinite(w) and w > 0 else None
