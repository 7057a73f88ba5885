"""Start poses: the home of a built-in arm, or the best-conditioned random configuration; and
the default camera that looks at the arm there (:func:`default_camera`).

The criterion (:func:`start_pose_score`) is the conditioning of the true image Jacobian J*
(2N x n), not of the 3 x n point Jacobian (whose sigma_min is 0 for every planar chain), with
joint-limit and image margins.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ...camera.pinhole import PinholeCamera
from ...model.robot import RobotModel
from ...regressors.unknowns import robot_translations
from ...sim.plant import default_torque_limits

#: Start configurations of known arms (well inside limits, away from singularities).
HOME = {
    "panda": [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785],  # the standard "ready" pose
    "ur5": [0.0, -1.2, 1.6, -1.9, -1.57, 0.0],
    "ur3": [0.0, -1.2, 1.6, -1.9, -1.57, 0.0],
    "ur10": [0.0, -1.2, 1.6, -1.9, -1.57, 0.0],
    "paper_3dof": [np.pi / 3, np.pi / 4, -np.pi / 3],
}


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


def position_jacobian(robot: RobotModel, q, data=None) -> np.ndarray:
    """Stacked (3N x n) Jacobians of the feature points."""
    data = data or robot.model.createData()
    pin.computeJointJacobians(robot.model, data, q)
    pin.updateFramePlacements(robot.model, data)
    J = pin.getFrameJacobian(robot.model, data, robot.frame_id, pin.LOCAL_WORLD_ALIGNED)
    R = data.oMf[robot.frame_id].rotation
    rows = []
    for c in robot.features:
        arm = R @ c
        S = np.array([[0, -arm[2], arm[1]], [arm[2], 0, -arm[0]], [-arm[1], arm[0], 0]])
        rows.append(J[:3] - S @ J[3:])
    return np.vstack(rows)


#: Joint-limit margin (fraction of each joint's range) below which a start pose is penalised:
#: the null-space drift of redundant arms over a run reaches ~0.15 of a range (measured on the
#: Kinova and the xarm7: with 0.15 their torque-law runs crossed limits, with 0.3 none did).
JOINT_MARGIN = 0.3


def image_jacobian(robot: RobotModel, camera: PinholeCamera, q, data=None):
    """True image Jacobian (2N x n) [px/rad] of the feature points at q, or None when a point
    is at or behind the camera. ``z`` times it is J* of eq. 20 at x_d = x."""
    data = data or robot.model.createData()
    pts = robot.feature_positions(q, data)
    z = camera.depth(pts)
    if not np.all(z > 1e-6):
        return None
    x = camera.project(pts, check=False)
    Jr = position_jacobian(robot, q, data)
    return np.vstack([camera.interaction_matrix(x[k]) @ Jr[3 * k:3 * k + 3] / z[k]
                      for k in range(robot.n_features)])


def _joint_margin(robot: RobotModel, q) -> float:
    """Smallest distance to a position limit as a fraction of the joint's range (0.5: centred;
    joints without finite limits do not count)."""
    model, margin = robot.model, 0.5
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nq != jm.nv:
            continue
        for i in range(jm.idx_q, jm.idx_q + jm.nq):
            lo, hi = model.lowerPositionLimit[i], model.upperPositionLimit[i]
            if np.isfinite(lo) and np.isfinite(hi) and hi > lo:
                margin = min(margin, (q[i] - lo) / (hi - lo), (hi - q[i]) / (hi - lo))
    return float(margin)


def _image_margin(camera: PinholeCamera, x) -> float:
    """Smallest distance [px] of the image points x (N, 2) to the image border (inf if the
    image is unbounded; negative outside)."""
    if camera.width is None or camera.height is None:
        return float("inf")
    return float(min(x[:, 0].min(), x[:, 1].min(), camera.width - x[:, 0].max(),
                     camera.height - x[:, 1].max()))


def start_pose_score(robot: RobotModel, q, camera: PinholeCamera | None = None,
                     image_margin_px: float = 60.0, data=None) -> float:
    """How good q is as a start pose (higher is better; -inf: unusable).

    The criterion works for spatial and planar chains alike: the conditioning
    sigma_min / sigma_max of the true image Jacobian J* (2N x n) seen by ``camera`` (default:
    :func:`default_camera` placed for q), times ``min(1, m / JOINT_MARGIN)`` for the
    joint-limit margin m (fraction of the range), and -inf when a point is behind the camera or
    closer than ``image_margin_px`` [px] to the image border (the desired circle must fit).
    """
    if camera is None:
        camera = default_camera(robot, q)
    J = image_jacobian(robot, camera, q, data)
    if J is None or not np.all(np.isfinite(J)):
        return -np.inf
    x = camera.project(robot.feature_positions(q, data), check=False)
    if _image_margin(camera, x) < image_margin_px:
        return -np.inf
    sv = np.linalg.svd(J, compute_uv=False)
    k = min(J.shape) - 1
    cond = float(sv[k] / sv[0]) if sv[0] > 0 else 0.0
    return cond * min(1.0, _joint_margin(robot, q) / JOINT_MARGIN)


def home_configuration(robot: RobotModel, seed: int = 0, samples: int = 300,
                       camera: PinholeCamera | None = None, max_gravity=None) -> np.ndarray:
    """A start configuration: the known home of a built-in arm (by its built-in name, never a
    file name), or the best :func:`start_pose_score` of ``samples`` seeded random
    configurations within the joint limits (and +-0.7 pi), seen by ``camera`` (default: the
    default camera placed for each candidate). ``max_gravity`` (nv,) [N m]: only poses whose
    gravity torque stays within it per joint (the known home too); the best-scored sample
    if none does."""
    data = robot.model.createData()
    cap = None if max_gravity is None else np.asarray(max_gravity, dtype=float)

    def holds(q):
        return cap is None or bool(np.all(
            np.abs(pin.computeGeneralizedGravity(robot.model, data, q)) <= cap))

    if robot.builtin in HOME and len(HOME[robot.builtin]) == robot.nv:
        home = robot.configuration(HOME[robot.builtin])
        if holds(home):
            return home
    rng = np.random.default_rng(seed)
    best, best_score = robot.neutral(), -np.inf
    fallback, fallback_score = best, -np.inf
    for _ in range(samples):
        q = robot.random_configuration(rng, spread=0.7 * np.pi)
        score = start_pose_score(robot, q, camera, data=data)
        if score > fallback_score:
            fallback, fallback_score = q, score
        if score > best_score and holds(q):
            best, best_score = q, score
    return best if best_score > -np.inf else fallback


#: Share of reduced torque limits that the gravity of a start pose chosen for them may use
#: (xArm7 at 30 %, 30 Hz / 1 frame / 0.5 px: with 0.5 the best such pose left the transpose
#: law at 1.55 px per point, above its 1.5 px threshold; with 0.7 all three laws pass,
#: 0.30 / 0.41 / 0.33 px).
GRAVITY_SHARE = 0.7


def start_for_torque_scale(robot: RobotModel, q0, scale, seed: int = 0):
    """:func:`holdable_start` for drives at ``scale`` x the URDF's effort limits; ``q0``
    itself when there is nothing to hold against (scale None or outside (0, 10], which
    :func:`visadapt.experiments.realism.scale_torque_limits` names, or limits not all finite)."""
    if scale is None or not 0 < float(scale) <= 10:
        return q0

    lim = default_torque_limits(robot.model)
    return holdable_start(robot, q0, float(scale) * lim, seed) if np.isfinite(lim).all() else q0


def holdable_start(robot: RobotModel, q0, limits, seed: int = 0):
    """``q0`` if its gravity torque is within ``limits`` [N m] (nv,) on every joint, else a
    start pose (:func:`home_configuration`) whose gravity is within :data:`GRAVITY_SHARE` x
    them: drives scaled down until they cannot hold the default start pose (xArm7 at 30 % of
    its effort limits: gravity alone is 37 % of joint 4's) start where the arm can stand."""
    lim = np.asarray(limits, dtype=float)
    g = pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q0)
    if np.all(np.abs(g) <= lim):
        return q0
    return home_configuration(robot, seed, max_gravity=GRAVITY_SHARE * lim)


