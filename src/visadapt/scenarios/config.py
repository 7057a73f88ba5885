"""Scenario files (TOML) for ``visadapt run --scenario FILE.toml``.

Every section and key is optional except ``[robot]`` (``name`` or ``urdf``). Example::

    [robot]
    name = "panda"                  # example-robot-data name, "paper_3dof", or: urdf = "arm.urdf"
    ee_frame = "panda_hand"
    lock = ["panda_finger_joint1", "panda_finger_joint2"]
    features = [[0.0, 0.0, 0.1]]    # offsets in the end-effector frame [m]
    q0 = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]   # one angle per DOF [rad]

    [camera]                        # default: looks at the arm from 1.2 x its reach
    eye = [1.2, 0.9, 0.9]           # [m]; or rotation = [[...]] and translation = [...]
    target = [0.4, 0.0, 0.4]
    fx = 800.0                      # fy, u0, v0, skew, width, height as well

    [unknowns]
    camera = "generic"              # or "declared" (rotation_known, square_pixels,
                                    # principal_point_known, skew_known, known_b)
    kinematics = "generic"          # "known", or a list like ["joint3.x", "panda_hand"]

    [estimates]
    seed = 0
    intrinsics_error = 0.2          # fraction
    position_error = 0.05           # [m]
    angle_error_deg = 5.0
    translation_error = 0.1         # fraction
    dynamics = "half"               # or "zero"

    [controller]
    kind = "all"                    # inverse-jacobian | transpose-jacobian | kinematic | all
    mode = "robust"                 # or "paper"
    [controller.gains]              # optional overrides of the scaled gains
    alpha = 5.0

    [trajectory]
    type = "circle"                 # circle | ellipse | minimum-jerk | paper
    radius = 40.0                   # [px]; ellipse: radii = [a, b]
    period = 6.0                    # [s]
    start_offset = 40.0             # initial image error [px]

    [run]
    duration = 20.0
    timing = "sampled"              # or "continuous"
    control_period = 0.001
    integrator_step = 0.001
    out = "out/panda"
"""

from __future__ import annotations

import os

import numpy as np

from ..camera import PinholeCamera
from ..controllers import CONTROLLERS, Gains
from ..errors import InputError, RobotFileNotFound, ScenarioError
from ..parameters import (
    camera_declared,
    camera_generic,
    kinematics_declared,
    kinematics_generic,
    kinematics_known,
)
from ..regressors.image import ImageRegressor
from ..robot import load_robot
from ..trajectories import Circle, Ellipse, MinimumJerk, PaperCircle
from .base import Scenario
from .generic import arm_scenario, default_camera, home_configuration

SCHEMA = {
    "robot": {"name", "urdf", "ee_frame", "lock", "features", "q0", "package_dirs"},
    "camera": {"eye", "target", "up", "fx", "fy", "u0", "v0", "skew", "width", "height",
               "rotation", "translation", "distance"},
    "unknowns": {"camera", "kinematics", "rotation_known", "square_pixels",
                 "principal_point_known", "skew_known", "known_b"},
    "estimates": {"seed", "intrinsics_error", "position_error", "angle_error_deg",
                  "translation_error", "dynamics"},
    "controller": {"kind", "mode", "gains"},
    "trajectory": {"type", "radius", "radii", "period", "start_offset", "center", "goal",
                   "duration"},
    "run": {"duration", "timing", "control_period", "integrator_step", "out"},
}
GAIN_KEYS = {"alpha", "K", "K1", "Gamma_d", "Gamma_z", "Gamma_perp"}


def _check_keys(section: str, table: dict, allowed: set) -> None:
    if not isinstance(table, dict):
        raise ScenarioError(section, "must be a table", f"[{section}] with keys {sorted(allowed)}")
    for key in table:
        if key not in allowed:
            raise ScenarioError(f"{section}.{key}", "unknown key", ", ".join(sorted(allowed)))


def _num(table, section, key, default=None, positive=False):
    if key not in table:
        return default
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise ScenarioError(f"{section}.{key}", f"must be a number, got {v!r}")
    if positive and v <= 0:
        raise ScenarioError(f"{section}.{key}", f"must be > 0, got {v!r}")
    return float(v)


def _vec(table, section, key, size=None, default=None):
    if key not in table:
        return default
    try:
        arr = np.asarray(table[key], dtype=float)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{section}.{key}", f"must be a list of numbers, got {table[key]!r}") from exc
    if size is not None and arr.shape != (size,):
        raise ScenarioError(f"{section}.{key}", f"must have {size} numbers, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ScenarioError(f"{section}.{key}", "contains NaN or infinity")
    return arr


def _choice(table, section, key, valid, default):
    v = table.get(key, default)
    if v not in valid:
        raise ScenarioError(f"{section}.{key}", f"got {v!r}", ", ".join(map(str, valid)))
    return v


def load_scenario_file(path: str) -> tuple[Scenario, dict]:
    """Read a TOML scenario; returns (scenario, run options {"controllers", "timing", "out"})."""
    import tomllib

    if not os.path.isfile(path):
        raise RobotFileNotFound(path, "scenario file")
    try:
        with open(path, "rb") as fh:
            cfg = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("(file)", f"not valid TOML: {exc}") from exc
    return scenario_from_dict(cfg, base_dir=os.path.dirname(os.path.abspath(path)))


def scenario_from_dict(cfg: dict, base_dir: str = ".") -> tuple[Scenario, dict]:
    """Build a scenario from a parsed scenario table (see the module docstring)."""
    for section in cfg:
        if section not in SCHEMA:
            raise ScenarioError(section, "unknown section", ", ".join(f"[{s}]" for s in SCHEMA))
    for section, keys in SCHEMA.items():
        _check_keys(section, cfg.get(section, {}), keys)
    rob = cfg.get("robot")
    if not rob or ("name" in rob) == ("urdf" in rob):
        raise ScenarioError("robot", "give exactly one of 'name' or 'urdf'",
                            "name = 'panda' | urdf = 'path/to/arm.urdf'")
    source = rob.get("name") or os.path.join(base_dir, rob["urdf"])
    features = rob.get("features")
    if features is not None:
        f = np.asarray(features, dtype=float)
        if f.ndim != 2 or f.shape[1] != 3:
            raise ScenarioError("robot.features", f"must be a list of [x, y, z], got shape {f.shape}")
    robot = load_robot(source, ee_frame=rob.get("ee_frame"), lock=rob.get("lock"), features=features,
                       package_dirs=rob.get("package_dirs", ()))
    q0 = _vec(rob, "robot", "q0", robot.nv)
    q0 = robot.configuration(q0) if q0 is not None else home_configuration(robot)

    cam_t = cfg.get("camera", {})
    fx = _num(cam_t, "camera", "fx", 800.0, positive=True)
    width = _num(cam_t, "camera", "width", 640.0, positive=True)
    height = _num(cam_t, "camera", "height", 480.0, positive=True)
    if "rotation" in cam_t or "translation" in cam_t:
        if "eye" in cam_t:
            raise ScenarioError("camera", "give either eye/target or rotation/translation")
        R = np.asarray(cam_t.get("rotation", np.eye(3)), dtype=float)
        camera = PinholeCamera(fx=fx, fy=_num(cam_t, "camera", "fy", fx), u0=_num(cam_t, "camera", "u0", width / 2),
                               v0=_num(cam_t, "camera", "v0", height / 2), skew=_num(cam_t, "camera", "skew", 0.0),
                               rotation=R, translation=_vec(cam_t, "camera", "translation", 3, np.zeros(3)),
                               width=width, height=height)
    elif "eye" in cam_t:
        target = _vec(cam_t, "camera", "target", 3, robot.feature_positions(q0).mean(axis=0))
        camera = PinholeCamera.look_at(_vec(cam_t, "camera", "eye", 3), target,
                                       _vec(cam_t, "camera", "up", 3, np.array([0.0, 0.0, 1.0])),
                                       fx=fx, fy=_num(cam_t, "camera", "fy"), u0=_num(cam_t, "camera", "u0"),
                                       v0=_num(cam_t, "camera", "v0"), width=width, height=height,
                                       skew=_num(cam_t, "camera", "skew", 0.0))
    else:
        camera = default_camera(robot, q0, _num(cam_t, "camera", "distance", None, positive=True),
                                fx=fx, width=int(width), height=int(height))

    unk = cfg.get("unknowns", {})
    cam_kind = _choice(unk, "unknowns", "camera", ("generic", "declared"), "generic")
    if cam_kind == "generic":
        cpar = camera_generic()
    else:
        cpar = camera_declared(camera, rotation_known=bool(unk.get("rotation_known", True)),
                               square_pixels=bool(unk.get("square_pixels", False)),
                               principal_point_known=bool(unk.get("principal_point_known", False)),
                               skew_known=bool(unk.get("skew_known", True)),
                               known_b=tuple(int(i) for i in unk.get("known_b", ())))
    kin = unk.get("kinematics", "generic")
    if kin == "generic":
        kpar = kinematics_generic(robot)
    elif kin == "known":
        kpar = kinematics_known(robot)
    elif isinstance(kin, list) and all(isinstance(k, str) for k in kin):
        kpar = kinematics_declared(robot, kin)
    else:
        raise ScenarioError("unknowns.kinematics", f"got {kin!r}",
                            "'generic', 'known', or a list like ['joint3.x', 'joint4']")
    image = ImageRegressor(robot, cpar, kpar)

    est = cfg.get("estimates", {})
    ctrl = cfg.get("controller", {})
    traj_t = cfg.get("trajectory", {})
    run_t = cfg.get("run", {})
    kind = _choice(ctrl, "controller", "kind", (*CONTROLLERS, "all"), "all")
    mode = _choice(ctrl, "controller", "mode", ("paper", "robust"), "robust")
    duration = _num(run_t, "run", "duration", 20.0, positive=True)
    ttype = _choice(traj_t, "trajectory", "type", ("circle", "ellipse", "minimum-jerk", "paper"), "circle")
    x0 = camera.project(robot.feature_positions(q0)).ravel()
    radius = _num(traj_t, "trajectory", "radius", 40.0, positive=True)
    period = _num(traj_t, "trajectory", "period", 6.0, positive=True)
    offset = _num(traj_t, "trajectory", "start_offset", radius)
    center = _vec(traj_t, "trajectory", "center", None)
    trajectory = None
    if ttype == "paper":
        trajectory = PaperCircle()
    elif ttype == "ellipse":
        radii = _vec(traj_t, "trajectory", "radii", 2, np.array([radius, radius]))
        c = center if center is not None else x0 + np.tile([offset - radii[0], 0.0], robot.n_features)
        trajectory = Ellipse(c.reshape(-1, 2), radii, period)
    elif ttype == "minimum-jerk":
        goal = _vec(traj_t, "trajectory", "goal", 2 * robot.n_features)
        if goal is None:
            raise ScenarioError("trajectory.goal", "required for type 'minimum-jerk'", "[u, v, ...] in px")
        trajectory = MinimumJerk(x0, goal, _num(traj_t, "trajectory", "duration", 3.0, positive=True))
    elif center is not None:
        trajectory = Circle(center.reshape(-1, 2), radius, period)

    gains = None
    if "gains" in ctrl:
        _check_keys("controller.gains", ctrl["gains"], GAIN_KEYS)
    scenario = arm_scenario(
        robot, camera=camera, q0=q0, duration=duration, mode=mode,
        seed=int(est.get("seed", 0)), radius_px=radius, period=period, start_offset_px=offset,
        intrinsics_error=_num(est, "estimates", "intrinsics_error", 0.2),
        position_error=_num(est, "estimates", "position_error", 0.05),
        angle_error_deg=_num(est, "estimates", "angle_error_deg", 5.0),
        translation_error=_num(est, "estimates", "translation_error", 0.1),
        dynamics_estimate=_choice(est, "estimates", "dynamics", ("half", "zero"), "half"),
        image=image,
        control_period=_num(run_t, "run", "control_period", 0.001, positive=True),
        integrator_step=_num(run_t, "run", "integrator_step", 0.001, positive=True),
        gains=gains, trajectory=trajectory,
    )
    if "gains" in ctrl:
        base = scenario.gains
        over = {k: ctrl["gains"][k] for k in ctrl["gains"]}
        try:
            gains = Gains(**{**base.__dict__, **over})
            gains.matrices(robot.nv, 2 * robot.n_features, scenario.dynamics.p, image.m1, image.m2)
        except InputError as exc:
            raise ScenarioError("controller.gains", str(exc)) from exc
        scenario = scenario.with_(gains=gains)
    options = {
        "controllers": list(CONTROLLERS) if kind == "all" else [kind],
        "timing": _choice(run_t, "run", "timing", ("sampled", "continuous"), "sampled"),
        "out": run_t.get("out"),
    }
    return scenario, options
