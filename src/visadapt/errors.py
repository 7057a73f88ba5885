"""Typed errors of visadapt.

Every error derives from :class:`VisadaptError` and carries the data that
describes the problem (the bad value, what would be valid), so callers can
react programmatically and the CLI can print one clear line.

Two families:

* :class:`InputError` (also a ``ValueError``): bad input to a public entry
  point (file, URDF, frame or joint name, array shape, gain, timing, scenario).
* :class:`RuntimeFault`: a fault found while running (rank loss of the
  estimated Jacobian in strict mode, divergence, non-finite state).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np


class VisadaptError(Exception):
    """Base class of every error raised by visadapt."""


class InputError(VisadaptError, ValueError):
    """Invalid input to a public entry point."""


# -- files and robot descriptions -------------------------------------------------------------


class RobotFileNotFound(InputError, FileNotFoundError):
    """A URDF (or scenario) path does not exist."""

    def __init__(self, path: str, what: str = "URDF file"):
        self.path = str(path)
        self.what = what
        super().__init__(f"{what} not found: {short(self.path, 300)}")


class InvalidURDF(InputError):
    """A URDF could not be parsed or is inconsistent."""

    def __init__(self, path: str, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"invalid URDF {short(self.path, 300)}: {reason}")


class XacroFile(InvalidURDF):
    """The file is a xacro template, not a URDF."""

    def __init__(self, path: str):
        super().__init__(path, "this is a xacro file (it uses xacro macros or ${...} expressions), "
                               "not a URDF; expand it first: 'xacro FILE.urdf.xacro > arm.urdf' "
                               "(ROS xacro, or 'pip install xacro')")


class NoUsableInertia(InputError):
    """The URDF's inertias cannot drive a torque-controlled plant (singular mass matrix)."""

    def __init__(self, links: Sequence[str], reason: str):
        self.links = tuple(links)
        self.reason = reason
        super().__init__(
            f"the torque laws need the arm's inertia, but {reason}: links {_listing(self.links, 8)}; "
            "give every moving link <mass value> > 0 and a positive-definite <inertia> "
            "(ixx, iyy, izz > 0), or use the kinematic law (--controller kinematic)"
        )


def short(value, limit: int = 80) -> str:
    """``repr(value)`` cut to ``limit`` characters (error messages never echo huge inputs)."""
    s = repr(value)
    return s if len(s) <= limit else f"{s[: limit - 20]}... ({len(s)} characters)"


def _listing(names: Iterable[str], limit: int = 40) -> str:
    names = list(names)
    shown = ", ".join(short(str(n), 80) for n in names[:limit])
    more = f", ... ({len(names) - limit} more)" if len(names) > limit else ""
    return shown + more


class FrameNotFound(InputError, KeyError):
    """An end-effector (or other) frame name is not in the model."""

    def __init__(self, name: str, available: Sequence[str]):
        self.name = name
        self.available = tuple(available)
        super().__init__(f"frame {short(name)} not found; frames in the model: {_listing(available)}")

    def __str__(self) -> str:  # KeyError would quote the message
        return self.args[0]


class JointNotFound(InputError, KeyError):
    """A joint name (to lock, or to declare uncertain) is not in the model."""

    def __init__(self, name: str, available: Sequence[str]):
        self.name = name
        self.available = tuple(available)
        super().__init__(f"joint {short(name)} not found; joints in the model: {_listing(available)}")

    def __str__(self) -> str:
        return self.args[0]


class UnsupportedRobot(InputError):
    """The model is outside what the controllers handle."""


class FloatingBase(UnsupportedRobot):
    """The model has a floating (free-flyer or planar) base."""

    def __init__(self, joint_type: str):
        self.joint_type = joint_type
        super().__init__(
            f"floating base ({joint_type}) is not supported: visadapt needs a fixed-base arm; "
            "load the URDF without a root free-flyer joint"
        )


class TooFewJoints(UnsupportedRobot):
    """Fewer than two actuated degrees of freedom (the paper assumes n >= 2)."""

    def __init__(self, dof: int):
        self.dof = dof
        super().__init__(f"the arm has {dof} degree(s) of freedom; at least 2 are needed (n >= 2)")


class UnsupportedJoint(UnsupportedRobot):
    """A joint type the linear kinematic parameterisation cannot express."""

    def __init__(self, joint: str, joint_type: str):
        self.joint = joint
        self.joint_type = joint_type
        super().__init__(
            f"joint '{joint}' has type {joint_type}; only 1-DOF revolute joints "
            "(RX/RY/RZ, unaligned, continuous) are supported on the end-effector chain"
        )


# -- arrays, gains, timing --------------------------------------------------------------------


class ShapeError(InputError):
    """An array has the wrong shape."""

    def __init__(self, name: str, expected: tuple, got: tuple):
        self.name = name
        self.expected = tuple(expected)
        self.got = tuple(got)
        super().__init__(f"'{name}' must have shape {self.expected}, got {self.got}")


class NonFiniteInput(InputError):
    """An input array contains NaN or infinity."""

    def __init__(self, name: str):
        self.name = name
        super().__init__(f"'{name}' contains NaN or infinite values")


class InvalidGain(InputError):
    """A gain is not (symmetric) positive (semi)definite, or has the wrong size."""

    def __init__(self, name: str, reason: str):
        self.name = name
        self.reason = reason
        super().__init__(f"invalid gain '{name}': {reason}")


class InvalidTiming(InputError):
    """Sampling periods or durations are inconsistent."""

    def __init__(self, reason: str):
        self.reason = reason
        super().__init__(f"invalid timing: {reason}")


class InvalidParameterization(InputError):
    """An unknown-parameter declaration cannot be built or applied."""


class InvalidTolerance(InputError):
    """A declared tolerance of the camera or the kinematics is not a valid number."""

    def __init__(self, name: str, reason: str):
        self.name = name
        super().__init__(f"invalid tolerance '{name}': {reason}")


class UncertifiedStart(InputError):
    """Robust mode cannot certify that J* keeps full row rank for every camera and arm within
    the declared tolerances at the task's poses (:mod:`visadapt.laws.rank_certificate`): the
    start is refused."""

    def __init__(self, sigma: float, bound: float, where: str):
        self.sigma = float(sigma)
        self.bound = float(bound)
        super().__init__(
            f"cannot certify the start: sigma_min(J*) falls to {self.sigma:.3g} px m/rad, below "
            f"the rank-loss bound {self.bound:.3g} px m/rad, for a camera and arm within the declared "
            f"tolerances at {where}; tighten the tolerances (visadapt.adaptation.parameter_sets.Tolerances) "
            "or start and aim farther from a singular configuration")


class PointBehindCamera(InputError):
    """A feature point is at or behind the camera's image plane (depth <= 0)."""

    def __init__(self, depth: float, index: int = 0):
        self.depth = float(depth)
        self.index = int(index)
        super().__init__(
            f"feature point {index} is at or behind the camera (depth {self.depth:.6g} m); "
            "depth must be > 0"
        )


class TrajectoryOutsideImage(InputError):
    """The desired image trajectory leaves the image rectangle."""

    def __init__(self, t: float, x: np.ndarray, width: float, height: float):
        self.t = float(t)
        self.x = np.asarray(x, dtype=float)
        self.width = width
        self.height = height
        super().__init__(
            f"desired trajectory leaves the image at t = {t:.3f} s: x_d = "
            f"{np.array2string(self.x, precision=1)} px, valid: 0 <= u <= {width}, "
            f"0 <= v <= {height}"
        )


class ScenarioError(InputError):
    """A scenario file (TOML) has a bad key or value."""

    def __init__(self, key: str, reason: str, valid: str | None = None):
        self.key = key
        self.reason = reason
        self.valid = valid
        tail = f"; valid: {valid}" if valid else ""
        super().__init__(f"scenario key '{key}': {reason}{tail}")


# -- outputs ----------------------------------------------------------------------------------


class OutputError(InputError):
    """An output folder cannot be used (not a folder, not writable, busy or not empty)."""

    def __init__(self, path: str, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"output folder {short(self.path, 300)}: {reason}")


class ResultFileDamaged(InputError):
    """A saved result cannot be read back (truncated, damaged, or not a visadapt result)."""

    def __init__(self, path: str, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"damaged result {short(self.path, 300)}: {reason}")


class ResourceLimit(InputError):
    """A request would need more memory or time than the limits allow (checked before
    anything is allocated)."""

    def __init__(self, what: str, value, limit, hint: str = ""):
        self.what = what
        self.value = value
        self.limit = limit
        super().__init__(f"{what} is {value}, above the limit {limit}" + (f"; {hint}" if hint else ""))


# -- runtime faults ---------------------------------------------------------------------------


class RuntimeFault(VisadaptError):
    """A fault detected while the controller or simulation runs."""


class NotStarted(RuntimeFault):
    """A controller whose robust-mode thresholds depend on the start was stepped before
    :meth:`~visadapt.laws.Controller.start`."""

    def __init__(self, name: str):
        self.name = name
        super().__init__(f"{name}: call start(t, q=..., x=..., x_d=...) before step() (robust mode "
                         "fixes its damping and rank-guard thresholds from sigma_min at the start)")


class RankDeficientJacobian(RuntimeFault):
    """The estimated Jacobian J*^ lost row rank (strict mode only; lenient mode damps)."""

    def __init__(self, sigma_min: float, threshold: float):
        self.sigma_min = float(sigma_min)
        self.threshold = float(threshold)
        super().__init__(
            f"estimated Jacobian J*^ is rank deficient: sigma_min = {self.sigma_min:.3g} "
            f"< threshold {self.threshold:.3g}"
        )


class Interrupted(RuntimeFault):
    """The run was stopped by a signal (SIGINT / SIGTERM); the partial result is kept."""

    def __init__(self, signal_name: str):
        self.signal_name = signal_name
        super().__init__(f"{signal_name} received")


class Diverged(RuntimeFault):
    """The closed loop left its bounds (non-finite state, runaway speed or error)."""

    def __init__(self, reason: str, t: float):
        self.reason = reason
        self.t = float(t)
        super().__init__(f"{reason} at t = {self.t:.4f} s")


# -- validation helpers -----------------------------------------------------------------------


def as_vector(value, name: str, size: int | None = None) -> np.ndarray:
    """Return ``value`` as a finite float vector, checking its length."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 1 or (size is not None and arr.shape[0] != size):
        raise ShapeError(name, (size if size is not None else -1,), arr.shape)
    if not np.all(np.isfinite(arr)):
        raise NonFiniteInput(name)
    return arr


def as_matrix(value, name: str, shape: tuple[int, int]) -> np.ndarray:
    """Return ``value`` as a finite float matrix of the given shape."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != tuple(shape):
        raise ShapeError(name, shape, arr.shape)
    if not np.all(np.isfinite(arr)):
        raise NonFiniteInput(name)
    return arr


def as_gain(value, name: str, size: int, allow_zero: bool = False) -> np.ndarray:
    """Return a gain as a symmetric positive-definite ``size x size`` matrix.

    A scalar means ``value * I``; a vector means ``diag(value)``. With
    ``allow_zero`` the gain may be positive semidefinite (e.g. adaptation off).
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidGain(name, f"must be a number, a vector or a matrix, got {value!r}") from None
    if arr.ndim == 0:
        arr = float(arr) * np.eye(size)
    elif arr.ndim == 1:
        if arr.shape[0] != size:
            raise InvalidGain(name, f"expected {size} diagonal entries, got {arr.shape[0]}")
        arr = np.diag(arr)
    elif arr.shape != (size, size):
        raise InvalidGain(name, f"expected a scalar, {size} entries or {size}x{size}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidGain(name, "contains NaN or infinite values")
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(arr).max(initial=0.0))):
        raise InvalidGain(name, "must be symmetric")
    eig_min = float(np.linalg.eigvalsh(arr).min()) if size else 1.0
    if eig_min < 0 or (eig_min == 0 and not allow_zero):
        kind = "positive semidefinite" if allow_zero else "positive definite"
        raise InvalidGain(name, f"must be {kind} (smallest eigenvalue {eig_min:.3g})")
    return arr
