"""Robot model: a fixed-base URDF arm, its end-effector frame and its feature points.

Loads a URDF (a path, or an example-robot-data name), locks named joints with
Pinocchio's reduced models (e.g. the Panda's fingers), checks that the arm is
something the controllers can handle (fixed base, n >= 2, revolute joints on the
end-effector chain) and holds the feature points as offsets in the end-effector
frame [m].
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
import pinocchio as pin

from ..errors import (
    FloatingBase,
    FrameNotFound,
    InputError,
    InvalidURDF,
    NonFiniteInput,
    NoUsableInertia,
    ResourceLimit,
    ShapeError,
    TooFewJoints,
    UnsupportedJoint,
    as_vector,
    short,
)
from .catalog import (
    DEFAULT_EE_FRAMES,
)
from .inertia import inertia_problem
from .loading import display_name, joints_to_lock, resolve_source
from .urdf import geometry_text, read_urdf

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

#: Most degrees of freedom accepted (the regressors grow with n^2).
MAX_DOF = 32
#: Most feature points accepted (building the image regressors grows fast with their number:
#: 8 points on the Panda take about 8 s, 16 about 35 s).
MAX_FEATURES = 8

class MimicJointWarning(UserWarning):
    """Joints were locked automatically (mimic joints, joints that do not move the tool)."""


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
        builtin: the built-in name whose defaults (start pose, ...) apply, or None for a
            URDF given by path.
    """

    model: pin.Model
    ee_frame: str
    features: np.ndarray
    name: str = "robot"
    urdf_path: str | None = None
    package_dirs: tuple[str, ...] = ()
    locked_joints: tuple[str, ...] = ()
    q_locked: np.ndarray | None = field(default=None, repr=False)
    builtin: str | None = None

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
        """Configuration size (nq > nv with continuous joints, stored as cos, sin)."""
        return self.model.nq

    @property
    def nv(self) -> int:
        """Number of degrees of freedom n."""
        return self.model.nv

    @property
    def n_features(self) -> int:
        """Number of feature points N."""
        return self.features.shape[0]

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the model's joints, in Pinocchio's order."""
        return tuple(self.model.names[1:])

    def with_features(self, features) -> RobotModel:
        """Return a copy with other feature-point offsets ``(N, 3)`` [m]."""
        return replace(self, features=_check_features(features))

    # -- configurations -------------------------------------------------------------------------
    def neutral(self) -> np.ndarray:
        """Pinocchio's neutral configuration (nq,) [rad]."""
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
        """A random configuration within the joint limits and within ``±spread`` [rad]."""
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

    # -- inertia --------------------------------------------------------------------------------
    @cached_property
    def inertia_problem(self) -> NoUsableInertia | None:
        """Why the URDF's inertias cannot drive a torque plant, or None
        (:func:`visadapt.model.inertia.inertia_problem`)."""
        return inertia_problem(self)

    def require_inertia(self) -> None:
        """Raise :class:`NoUsableInertia` if the torque laws cannot run on this arm."""
        if self.inertia_problem is not None:
            raise self.inertia_problem

    def geometry(self, kind: str = "visual") -> pin.GeometryModel:
        """Visual or collision geometry of the reduced model (loads meshes; slow).

        Mesh paths resolve inside :attr:`package_dirs` (or the URDF's folder) only; a mesh
        that is missing or lies outside them is drawn as a placeholder box, with a
        :class:`visadapt.model.urdf.MeshWarning` (see :func:`visadapt.model.urdf.geometry_text`).
        """
        if self.urdf_path is None:
            raise InputError("this robot has no URDF, so it has no geometry")
        gtype = pin.GeometryType.VISUAL if kind == "visual" else pin.GeometryType.COLLISION
        text = geometry_text(read_urdf(self.urdf_path), self.package_dirs)
        full = pin.buildModelFromXML(text)
        geom = pin.buildGeomFromUrdfString(full, text, gtype, package_dirs=[])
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
    try:
        arr = np.asarray(features, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"features must be (N, 3) offsets [m], got {short(features)}") from None
    if arr.ndim == 1 and arr.shape == (3,):
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
        raise ShapeError("features", (-1, 3), arr.shape)
    if arr.shape[0] > MAX_FEATURES:
        raise ResourceLimit("the number of feature points", arr.shape[0], MAX_FEATURES)
    if not np.all(np.isfinite(arr)):
        raise NonFiniteInput("features")
    return arr.copy()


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
        lock: joint names to lock (reduced model); default: the gripper of known arms, and
            for any arm the joints that do not move ``ee_frame`` (grippers, other branches).
        features: ``(N, 3)`` feature-point offsets in the end-effector frame [m]; default one
            point at the frame origin.
        q_lock: full-model configuration for the locked joints; default neutral.
        package_dirs: folders resolving ``package://`` paths (meshes, for the scene).
        name: display name; default the example-robot-data name, or the URDF's
            ``<robot name>`` (made safe as a folder name).

    Built-in defaults (tool frame, locked gripper, start pose) apply only to arms loaded by
    their built-in name (``"panda"``, ...), never to a URDF given by path, whatever it is
    called. ``<mimic>`` joints always follow another joint, so they are locked (a
    :class:`MimicJointWarning` names them); a mimic joint on the end-effector chain is an
    :class:`UnsupportedJoint`.

    Raises:
        RobotFileNotFound: no file at the given path.
        InvalidURDF: the URDF text is malformed (``XacroFile``: an unexpanded xacro).
        UnknownRobotName: a name that is neither a built-in arm nor a file.
        FrameNotFound: the end-effector frame is not in the model.
        JointNotFound: a joint to lock is not in the model.
        UnsupportedRobot: a floating base (``FloatingBase``), too few joints
            (``TooFewJoints``) or an unsupported joint (``UnsupportedJoint``).
        InputError: any other bad argument.
    """
    urdf, pkg, builtin = resolve_source(source, package_dirs)
    info, full = _full_model(urdf)
    auto = lock is None
    lock, mimic = joints_to_lock(list(full.names[1:]), lock, builtin, info.mimic)
    ee_frame = _ee_frame(full, ee_frame, builtin, lock)
    off_chain = _off_chain(full, ee_frame, mimic, info.mimic, lock, auto)
    lock += off_chain
    if mimic or off_chain:
        parts = ([f"mimic joints {mimic} (they follow other joints)"] if mimic else []) + (
            [f"joints {off_chain} (they do not move '{ee_frame}')"] if off_chain else [])
        warnings.warn("locked at q_lock: " + " and ".join(parts) + "; pass lock=[...] / --lock to "
                      "choose the locked joints", MimicJointWarning, stacklevel=2)
    model, q_ref = _reduced_model(full, lock, q_lock, builtin)
    if name is not None and not isinstance(name, str):
        raise InputError(f"name must be a string, got {short(name)}")
    robot = RobotModel(
        model=model,
        ee_frame=ee_frame,
        features=_check_features(np.zeros(3) if features is None else features),
        name=display_name(name or builtin or info.robot_name
                          or os.path.splitext(os.path.basename(urdf))[0]),
        urdf_path=urdf,
        package_dirs=pkg,
        locked_joints=tuple(lock),
        q_locked=q_ref,
        builtin=builtin,
    )
    for j in robot.chain:
        kind = model.joints[j].shortname()
        if kind not in REVOLUTE_JOINTS:
            if kind in FLOATING_JOINTS:
                raise FloatingBase(kind)
            raise UnsupportedJoint(model.names[j], kind)
    return robot


def _full_model(urdf: str):
    """``(URDF info, full Pinocchio model)``; a floating base is refused."""
    info = read_urdf(urdf)
    try:
        full = pin.buildModelFromXML(info.text)
    except (RuntimeError, ValueError) as exc:
        raise InvalidURDF(urdf, str(exc).strip().splitlines()[0] if str(exc) else "rejected") from exc
    for j in range(1, full.njoints):
        kind = full.joints[j].shortname()
        if kind in FLOATING_JOINTS and full.parents[j] == 0:
            raise FloatingBase(kind)
    return info, full


def _ee_frame(full: pin.Model, ee_frame, builtin: str | None, lock: list[str]) -> str:
    """The frame carrying the features: the one asked for, else the built-in arm's tool frame,
    else the last frame on the last revolute joint not locked when it ends a chain of two or
    more (a gripper's prismatic fingers after it are then off the chain, and locked), else
    the last frame on the last joint not locked."""
    frame_names = [f.name for f in full.frames]
    if ee_frame is None:
        ee_frame = DEFAULT_EE_FRAMES.get(builtin)
        if ee_frame is None or ee_frame not in frame_names:
            free = [j for j in range(1, full.njoints) if full.names[j] not in lock]
            revolute = [j for j in free if full.joints[j].shortname() in REVOLUTE_JOINTS]
            if revolute and len(full.supports[revolute[-1]]) > 2:  # an arm of >= 2 joints
                free = revolute
            last = free[-1] if free else full.njoints - 1
            ee_frame = [f.name for f in full.frames if f.parentJoint == last][-1]
    if not isinstance(ee_frame, str) or ee_frame not in frame_names:
        raise FrameNotFound(ee_frame if isinstance(ee_frame, str) else short(ee_frame), frame_names)
    return ee_frame


def _off_chain(full: pin.Model, ee_frame: str, mimic: list[str], follows: dict, lock: list[str],
               auto: bool) -> list[str]:
    """The joints off the end-effector chain, to lock too when the locks are the default
    (``auto``); a mimic joint on the chain is refused."""
    chain = {full.names[j] for j in full.supports[full.frames[frame_index(full, ee_frame)].parentJoint]}
    on_chain = [jn for jn in mimic if jn in chain]
    if on_chain:
        raise UnsupportedJoint(on_chain[0], f"mimic (follows '{follows[on_chain[0]]}') on the "
                               "end-effector chain; only independent")
    return [jn for jn in full.names[1:] if auto and jn not in chain and jn not in lock]


def _reduced_model(full: pin.Model, lock: list[str], q_lock, builtin: str | None):
    """``(model with the locked joints at q_lock, q_lock)``, its size checked."""
    lock_ids = [full.getJointId(jn) for jn in lock]
    q_ref = pin.neutral(full) if q_lock is None else as_vector(q_lock, "q_lock", full.nq)
    model = pin.buildReducedModel(full, lock_ids, q_ref) if lock_ids else full
    if builtin == "paper_3dof":
        model.gravity.linear = np.array([0.0, 0.0, -9.8])  # the paper's g (a7, a8 use 9.8)
    if model.nv < 2:
        raise TooFewJoints(model.nv)
    if model.nv > MAX_DOF:
        raise ResourceLimit("the number of degrees of freedom", model.nv, MAX_DOF,
                            "lock joints that do not move the features")
    return model, q_ref
