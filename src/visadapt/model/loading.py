"""Where an arm comes from and which of its joints are locked: the first steps of
:func:`visadapt.model.robot.load_robot`, before any Pinocchio model is reduced."""

from __future__ import annotations

import os
import re

from ..errors import InputError, JointNotFound, RobotFileNotFound, short
from .catalog import DEFAULT_LOCKED, SHIPPED, erd_urdf


def resolve_source(source, package_dirs) -> tuple[str, tuple[str, ...], str | None]:
    """``(URDF path, package folders, built-in name or None)`` of a URDF path, a shipped
    built-in (``"paper_3dof"``, ``"fr3"``) or an example-robot-data name; a URDF's own folder resolves
    ``package://`` by default."""
    if not isinstance(source, str | os.PathLike):
        raise InputError(f"robot: expected a URDF path or a robot name, got {short(source)}")
    source = str(source)
    if len(source) > 4096:
        raise InputError(f"robot: name or path of {len(source)} characters; at most 4096")
    pkg = package_folders(package_dirs)
    looks_like_path = (source.endswith((".urdf", ".xacro", ".xml")) or os.sep in source
                       or source.startswith("."))
    if source in SHIPPED:
        return SHIPPED[source], pkg, source
    if looks_like_path:
        if not os.path.isfile(source):
            raise RobotFileNotFound(source)
        urdf = os.path.abspath(source)
        return urdf, pkg or (os.path.dirname(urdf),), None
    urdf, erd_pkg = erd_urdf(source)
    return urdf, pkg + erd_pkg, source


def joints_to_lock(joint_names: list[str], lock, builtin: str | None, mimic: dict
                   ) -> tuple[list[str], list[str]]:
    """``(joints to lock, the mimic joints among them)``: the names asked for (default: the
    built-in arm's gripper), each checked, plus every ``<mimic>`` joint not asked for."""
    if lock is None:
        lock = DEFAULT_LOCKED.get(builtin, ())
    elif isinstance(lock, str) or not all(isinstance(j, str) for j in _names(lock, "lock")):
        raise InputError(f"lock must be a list of joint names, got {short(lock)}")
    lock = list(dict.fromkeys(lock))
    for jn in lock:
        if jn not in joint_names:
            raise JointNotFound(jn, joint_names)
    followers = [jn for jn in mimic if jn in joint_names and jn not in lock]
    return lock + followers, followers


def package_folders(package_dirs) -> tuple[str, ...]:
    """The ``package_dirs`` argument as absolute paths of existing folders."""
    if isinstance(package_dirs, str | os.PathLike):
        package_dirs = (package_dirs,)
    try:
        dirs = tuple(package_dirs)
    except TypeError:
        raise InputError(f"package_dirs must be a list of folders, got {short(package_dirs)}") from None
    for d in dirs:
        if not isinstance(d, str | os.PathLike) or len(str(d)) > 4096:
            raise InputError(f"package_dirs: {short(d)} is not a folder path")
        if not os.path.isdir(d):
            raise InputError(f"package_dirs: {short(str(d))} is not an existing folder")
    return tuple(os.path.abspath(d) for d in dirs)


def display_name(text: str) -> str:
    """A name safe as a folder name: letters, digits, '_', '-', '.', at most 64 characters."""
    clean = re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("._")[:64]
    return clean or "robot"


def _names(value, what):
    try:
        return list(value)
    except TypeError:
        raise InputError(f"{what} must be a list of joint names, got {short(value)}") from None
