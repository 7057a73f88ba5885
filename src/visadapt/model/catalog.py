"""Built-in robots: the paper's arm, the Franka FR3 and the example-robot-data arms, with
their defaults.

``"fr3"`` is the FR3 URDF that franky-sim ships (Franka Robotics' ``franka_description``,
Apache-2.0; ``robots/fr3/NOTICE``), kinematics and inertias unchanged, with the mesh
geometry removed (no meshes are shipped); joints ``fr3_joint1`` .. ``fr3_joint7`` (franky's
names), tool frame ``fr3_hand_tcp``, the fingers locked.

Defaults (tool frame, locked gripper joints; start poses live in
:data:`visadapt.experiments.scenarios.start_pose.HOME`) are keyed by the built-in name a robot is loaded by,
never by a URDF's file name.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

from ..errors import InputError, short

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
    "fr3": "fr3_hand_tcp",
}
#: Joints locked by default for example-robot-data arms (grippers).
DEFAULT_LOCKED = {"panda": ("panda_finger_joint1", "panda_finger_joint2"), "z1": ("jointGripper",),
                  "fr3": ("fr3_finger_joint1", "fr3_finger_joint2")}

_DATA = os.path.join(os.path.dirname(os.path.dirname(__file__)), "data")
PAPER_3DOF_URDF = os.path.join(_DATA, "paper_3dof.urdf")
#: the built-in robots shipped as URDF files in the package: name -> path
SHIPPED = {"paper_3dof": PAPER_3DOF_URDF, "fr3": os.path.join(_DATA, "fr3.urdf")}


class UnknownRobotName(InputError):
    """An example-robot-data name that does not exist."""

    def __init__(self, name: str, available: Sequence[str]):
        self.name = name
        self.available = tuple(available)
        super().__init__(
            f"unknown robot {short(name)}: give a URDF path or one of "
            + ", ".join(f"'{a}'" for a in self.available)
        )


def robot_names() -> tuple[str, ...]:
    """Names accepted by :func:`load_robot` besides URDF paths."""
    try:
        from example_robot_data.robots_loader import ROBOTS
    except ImportError:  # loader-free install
        return tuple(SHIPPED)
    return (*SHIPPED, *sorted(ROBOTS))


#: example-robot-data 5.0.0 registers ROBOTS["ur3"] as the UR5 loader (it loads the UR5);
#: the UR3's own file is shipped, so use it.
_ERD_FILE_FIXES = {"ur3": os.path.join("ur_description", "urdf", "ur3_robot.urdf")}


def erd_urdf(name: str) -> tuple[str, tuple[str, ...]]:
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


