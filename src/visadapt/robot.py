"""Robot model: a fixed-base URDF arm, its end-effector frame and its feature points.

Loads a URDF (a path, or an example-robot-data name), locks named joints with
Pinocchio's reduced models (e.g. the Panda's fingers), checks that the arm is
something the controllers can handle (fixed base, n >= 2, revolute joints on the
end-effector chain) and holds the feature points as offsets in the end-effector
frame [m].
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
import pinocchio as pin

from .errors import (
    FloatingBase,
    FrameNotFound,
    InputError,
    InvalidURDF,
    JointNotFound,
    NonFiniteInput,
    RobotFileNotFound,
    ShapeError,
    TooFewJoints,
    UnsupportedJoint,
    as_vector,
)

REVOLUTE_JOINTS = frozenset(
    {
        "JointModelRX",
        "JointModelRY",
        "JointModelRZ",
        "JointModelRevoluteUnaligned",
        "JointModelRUBX",
        "JointModelRUBY",
        "JointModelRUBZ",
        "JointModelRevoluteUnboundedUnaligned",
    }
)
FLOATING_JOINTS = frozenset({"JointModelFreeFlyer", "JointModelPlanar", "JointModelSpherical"})

#: Default end-effector frames of the example-robot-data arms we know.
DEFAULT_EE_FRAMES = {
    "panda": "panda_hand",
    "ur3": "tool0",
    "ur5": "tool0",
    "ur10": "tool0",
    "ur3_limited": "tool0",
    "ur5_limited": "tool0",
    "ur10_limited": "tool0",
    "kinova": "j2s6s200_end_effector",
    "z1": "gripperStator",
    "xarm7": "link_eef",
}
#: Joints locked by default for example-robot-data arms (grippers).
DEFAULT_LOCKED = {"panda": ("panda_finger_joint1", "panda_finger_joint2"), "z1": ("jointGripper",)}

PAPER_3DOF_URDF = os.path.join(os.path.dirname(__file__), "data", "paper_3dof.urdf")


class UnknownRobotName(InputError):
    """An example-robot-data name that does not exist."""

    def __init__(self, name: str, available: Sequence[str]):
        self.name = name
        self.available = tuple(available)
        super().__init__(
            f"unknown robot '{name}': give a URDF path or one of "
            + ", ".join(f"'{a}'" for a in self.available)
        )


def robot_names() -> tuple[str, ...]:
    """Names accepted by :func:`load_robot` besides URDF paths."""
    try:
        from example_robot_data.robots_loader import ROBOTS
    except ImportError:  # loader-free install
        return ("paper_3dof",)
    return ("paper_3dof", *sorted(ROBOTS))


@dataclass(frozen=True, eq=False)
class RobotModel:
    """A fixed-base arm ready for visual servoing.

    Attributes:
        model: the (reduced) Pinocchio model; its inertias are the *true* dynamics.
        ee_frame: name of the end-effector frame the feature points are attached to.
        features: ``(N, 3)`` feature-point offsets in the end-effector frame [m].
        name: a short name (example-robot-data name or URDF stem).
        urdf_path: the URDF the model came from.
        package_dirs: folders that resolve ``package://`` mesh paths.
        locked_joints: names of the joints locked by the reduction.
        q_locked: configuration of the full model used for the locked joints.
    """

    model: pin.Model
    ee_frame: str
    features: np.ndarray
    name: str = "robot"
    urdf_path: str | None = None
    package_dirs: tuple[str, ...] = ()
    locked_joints: tuple[str, ...] = ()
    q_locked: np.ndarray | None = field(default=None, repr=False)

    # -- structure ------------------------------------------------------------------------------
    @cached_property
    def frame_id(self) -> int:
        return frame_index(self.model, self.ee_frame)

    @cached_property
    def ee_joint(self) -> int:
        """Index of the joint the end-effector frame is attached to."""
        return int(self.model.frames[self.frame_id].parentJoint)

    @cached_property
    def chain(self) -> tuple[int, ...]:
        """Joint indices from the base to the end-effector joint (universe excluded)."""
        return tuple(int(j) for j in self.model.supports[self.ee_joint] if j != 0)

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nv(self) -> int:
        """Number of degrees of freedom n."""
        return self.model.nv

    @property
    def n_features(self) -> int:
        return self.features.shape[0]

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self.model.names[1:])

    def with_features(self, features) -> RobotModel:
        """Return a copy with other feature-point offsets ``(N, 3)`` [m]."""
        return replace(self, features=_check_features(features))

    # -- configurations -------------------------------------------------------------------------
    def neutral(self) -> np.ndarray:
        return pin.neutral(self.model)

    def configuration(self, angles) -> np.ndarray:
        """Configuration vector q (size nq) from one angle per DOF [rad].

        Continuous joints are stored by Pinocchio as (cos, sin); this builds them.
        """
        angles = as_vector(angles, "joint angles", self.nv)
        return pin.integrate(self.model, self.neutral(), angles)

    def angles(self, q) -> np.ndarray:
        """One angle per DOF [rad] from a configuration q (inverse of :meth:`configuration`)."""
        return pin.difference(self.model, self.neutral(), np.asarray(q, dtype=float))

    def random_configuration(self, rng: np.random.Generator, spread: float = np.pi) -> np.ndarray:
        """A random configuration within the joint limits (and within ``±spread`` rad)."""
        lo = np.maximum(self.model.lowerPositionLimit, -spread)
        hi = np.minimum(self.model.upperPositionLimit, spread)
        angles = np.empty(self.nv)
        for j in range(1, self.model.njoints):
            jm = self.model.joints[j]
            if jm.nq == jm.nv:
                a, b = lo[jm.idx_q], hi[jm.idx_q]
            else:
                a, b = -spread, spread
            if not (np.isfinite(a) and np.isfinite(b) and b > a):
                a, b = -spread, spread
            angles[jm.idx_v] = rng.uniform(a, b)
        return self.configuration(angles)

    # -- kinematics -----------------------------------------------------------------------------
    def feature_positions(self, q, data: pin.Data | None = None) -> np.ndarray:
        """World (base-frame) positions ``(N, 3)`` of the feature points [m]."""
        data = data if data is not None else self.model.createData()
        pin.framesForwardKinematics(self.model, data, np.asarray(q, dtype=float))
        oMf = data.oMf[self.frame_id]
        return oMf.translation + self.features @ oMf.rotation.T

    def geometry(self, kind: str = "visual") -> pin.GeometryModel:
        """Visual or collision geometry of the reduced model (loads meshes; slow)."""
        if self.urdf_path is None:
            raise InputError("this robot has no URDF, so it has no geometry")
        gtype = pin.GeometryType.VISUAL if kind == "visual" else pin.GeometryType.COLLISION
        full = pin.buildModelFromUrdf(self.urdf_path)
        geom = pin.buildGeomFromUrdf(full, self.urdf_path, gtype, package_dirs=list(self.package_dirs))
        if not self.locked_joints:
            return geom
        ids = [full.getJointId(n) for n in self.locked_joints]
        _, (geom_red,) = pin.buildReducedModel(full, [geom], ids, self.q_locked)
        return geom_red


_FRAME_PREFERENCE = ("OP_FRAME", "BODY", "FIXED_JOINT", "JOINT", "SENSOR")


def frame_index(model: pin.Model, name: str) -> int:
    """Index of the frame called ``name``; when names repeat (a body and its joint share a
    name in some URDFs), prefer operational frames, then bodies, then fixed joints."""
    matches = [i for i, f in enumerate(model.frames) if f.name == name]
    if not matches:
        raise FrameNotFound(name, [f.name for f in model.frames])

    def rank(i):
        kind = str(model.frames[i].type).rsplit(".", 1)[-1]
        return _FRAME_PREFERENCE.index(kind) if kind in _FRAME_PREFERENCE else len(_FRAME_PREFERENCE)

    return min(matches, key=rank)


def _check_features(features) -> np.ndarray:
    arr = np.asarray(features, dtype=float)
    if arr.ndim == 1 and arr.shape == (3,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
        raise ShapeError("features", (-1, 3), arr.shape)
    if not np.all(np.isfinite(arr)):
        raise NonFiniteInput("features")
    return arr.copy()


#: example-robot-data 5.0.0 registers ROBOTS["ur3"] as the UR5 loader (it loads the UR5);
#: the UR3's own file is shipped, so use it.
_ERD_FILE_FIXES = {"ur3": os.path.join("ur_description", "urdf", "ur3_robot.urdf")}


def _erd_urdf(name: str) -> tuple[str, tuple[str, ...]]:
    """URDF path and package dirs of an example-robot-data robot."""
    try:
        from example_robot_data.robots_loader import ROBOTS, load_full
    except ImportError as exc:  # pragma: no cover - loader not installed
        raise UnknownRobotName(name, ("paper_3dof",)) from exc
    if name not in ROBOTS:
        raise UnknownRobotName(name, robot_names())
    import contextlib
    import io

    loader = ROBOTS[name]
    urdf = None
    try:
        from example_robot_data.robots_loader import getModelPath

        sub = _ERD_FILE_FIXES.get(name) or os.path.join(loader.path, loader.urdf_subpath,
                                                         loader.urdf_filename)
        candidate = os.path.join(getModelPath(sub), sub)
        urdf = candidate if os.path.isfile(candidate) else None
    except (AttributeError, OSError, ImportError):
        urdf = None
    if urdf is None:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            _, _, urdf, _ = load_full(name)
    share = os.path.abspath(os.path.join(os.path.dirname(urdf), "..", "..", "..", ".."))
    robots_dir = os.path.abspath(os.path.join(os.path.dirname(urdf), "..", ".."))
    return urdf, (share, robots_dir)


def _validate_urdf(path: str) -> None:
    """Parse with yourdfpy to give a readable reason for a bad URDF."""
    try:
        import yourdfpy
    except ImportError:  # pragma: no cover
        return
    try:
        urdf = yourdfpy.URDF.load(
            path, build_scene_graph=False, load_meshes=False, build_collision_scene_graph=False
        )
    except Exception as exc:  # lxml / yourdfpy parse errors
        reason = f"{type(exc).__name__}: {exc}"
        try:  # a clearer reason when the file is not XML at all
            import xml.etree.ElementTree as ET

            ET.parse(path)
        except ET.ParseError as xml_exc:
            reason = f"not well-formed XML ({xml_exc})"
        raise InvalidURDF(path, reason) from exc
    if not urdf.robot.links:
        raise InvalidURDF(path, "no <link> elements")
    link_names = {link.name for link in urdf.robot.links}
    for joint in urdf.robot.joints:
        for role, link in (("parent", joint.parent), ("child", joint.child)):
            if link not in link_names:
                raise InvalidURDF(path, f"joint '{joint.name}' names unknown {role} link '{link}'")
    for joint in urdf.robot.joints:
        if joint.type in ("revolute", "continuous", "prismatic") and joint.axis is not None:
            if np.linalg.norm(np.asarray(joint.axis, dtype=float)) < 1e-9:
                raise InvalidURDF(path, f"joint '{joint.name}' has a zero axis (it moves nothing)")
    children = [j.child for j in urdf.robot.joints]
    if len(children) != len(set(children)):
        raise InvalidURDF(path, "a link is the child of two joints (not a tree)")
    roots = link_names - set(children)
    if len(roots) != 1:
        raise InvalidURDF(path, f"expected one root link, found {sorted(roots)}")


def load_robot(
    source: str = "paper_3dof",
    ee_frame: str | None = None,
    lock: Sequence[str] | None = None,
    features=None,
    q_lock=None,
    package_dirs: Sequence[str] = (),
    name: str | None = None,
) -> RobotModel:
    """Load an arm from a URDF path or an example-robot-data name.

    Args:
        source: path to a ``.urdf`` file, ``"paper_3dof"`` or an example-robot-data name.
        ee_frame: frame carrying the feature points; default: the arm's known tool frame, or
            the last frame on the last joint.
        lock: joint names to lock (reduced model); default: the gripper of known arms.
        features: ``(N, 3)`` feature-point offsets in the end-effector frame [m]; default one
            point at the frame origin.
        q_lock: full-model configuration for the locked joints; default neutral.
        package_dirs: folders resolving ``package://`` paths of a URDF given by path.
        name: display name; default derived from ``source``.

    Raises:
        RobotFileNotFound, InvalidURDF, UnknownRobotName, FrameNotFound, JointNotFound,
        FloatingBase, TooFewJoints, UnsupportedJoint.
    """
    source = str(source)
    looks_like_path = source.endswith(".urdf") or os.sep in source or source.startswith(".")
    if source == "paper_3dof":
        urdf, pkg = PAPER_3DOF_URDF, tuple(package_dirs)
        default_name = "paper_3dof"
    elif looks_like_path:
        if not os.path.isfile(source):
            raise RobotFileNotFound(source)
        urdf = os.path.abspath(source)
        pkg = tuple(package_dirs) or (os.path.dirname(urdf),)
        default_name = os.path.splitext(os.path.basename(source))[0]
    else:
        urdf, pkg = _erd_urdf(source)
        pkg = tuple(package_dirs) + pkg
        default_name = source
    _validate_urdf(urdf)
    try:
        full = pin.buildModelFromUrdf(urdf)
    except (RuntimeError, ValueError) as exc:
        raise InvalidURDF(urdf, str(exc).strip().splitlines()[0] if str(exc) else "rejected") from exc

    for j in range(1, full.njoints):
        kind = full.joints[j].shortname()
        if kind in FLOATING_JOINTS and full.parents[j] == 0:
            raise FloatingBase(kind)

    if lock is None:
        lock = DEFAULT_LOCKED.get(source, ())
    joint_names = list(full.names[1:])
    lock_ids = []
    for jn in lock:
        if jn not in joint_names:
            raise JointNotFound(jn, joint_names)
        lock_ids.append(full.getJointId(jn))
    q_ref = pin.neutral(full) if q_lock is None else as_vector(q_lock, "q_lock", full.nq)
    model = pin.buildReducedModel(full, lock_ids, q_ref) if lock_ids else full

    if source == "paper_3dof":
        model.gravity.linear = np.array([0.0, 0.0, -9.8])  # the paper's g (a7, a8 use 9.8)
    if model.nv < 2:
        raise TooFewJoints(model.nv)
    frame_names = [f.name for f in model.frames]
    if ee_frame is None:
        ee_frame = DEFAULT_EE_FRAMES.get(source)
        if ee_frame is None or ee_frame not in frame_names:
            last = model.njoints - 1
            on_last = [f.name for f in model.frames if f.parentJoint == last]
            ee_frame = on_last[-1]
    if ee_frame not in frame_names:
        raise FrameNotFound(ee_frame, frame_names)

    robot = RobotModel(
        model=model,
        ee_frame=ee_frame,
        features=_check_features(np.zeros(3) if features is None else features),
        name=name or default_name,
        urdf_path=urdf,
        package_dirs=pkg,
        locked_joints=tuple(lock),
        q_locked=q_ref,
    )
    for j in robot.chain:
        kind = model.joints[j].shortname()
        if kind not in REVOLUTE_JOINTS:
            if kind in FLOATING_JOINTS:
                raise FloatingBase(kind)
            raise UnsupportedJoint(model.names[j], kind)
    return robot
