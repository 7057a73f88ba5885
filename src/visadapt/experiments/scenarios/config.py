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
    type = "auto"                   # auto | circle | ellipse | minimum-jerk | paper | pose
                                    # (auto: pose from 3 points on, else circle)
    radius = 40.0                   # [px]; ellipse: radii = [a, b]
    amplitude = 0.1                 # pose: joint amplitude [rad] (period as well)
    period = 6.0                    # [s]
    start_offset = 40.0             # initial image error [px]

    [loop]                          # robust mode's loop (paper mode: refused)
    predict_image = true            # latency compensation of every frame
    observer_tau = 0.05             # image observer time constant [s] (0: off)
    observer_bias = true
    torque_stop = 10.0              # x the effort limits (0: off)
    governor = 0.0                  # reference governor (0: off)

    [run]
    duration = 20.0
    timing = "sampled"              # or "continuous"
    control_period = 0.001
    integrator_step = 0.001
    out = "out/panda"               # below this file's folder (default: ./out/<robot>)

Paths (``robot.urdf``, ``robot.package_dirs``, ``run.out``) are resolved against the scenario
file's folder and must stay below it (``--allow-outside-paths`` lifts that). Every value is
checked before use (:mod:`visadapt.experiments.scenarios.fields`): a bad one is a
:class:`~visadapt.errors.ScenarioError` naming the key, what was given and what is valid.
"""

from __future__ import annotations

import os

import numpy as np

from ...camera.pinhole import PinholeCamera
from ...errors import InputError, RobotFileNotFound, ScenarioError, short
from ...laws import CONTROLLERS, Gains
from ...model.robot import MAX_FEATURES, RobotModel, load_robot
from ...regressors.image import ImageRegressor
from ...regressors.unknowns import (
    camera_declared,
    camera_generic,
    kinematics_declared,
    kinematics_generic,
    kinematics_known,
)
from ..limits import check_run_size
from ..realism import SENSING_KEYS, control_period, integrator_step_for, sensor_model
from .base import Scenario
from .fields import (
    MAX_FILE_BYTES,
    MAX_STRING,
    VISION_KEYS,
    _bool,
    _check_keys,
    _choice,
    _mat,
    _num,
    _path,
    _str,
    _strings,
    _vec,
    dynamic_coordinates,
    loop_table,
    plant_table,
    vision_robot,
)
from .generic import EstimateErrors, arm_scenario
from .start_pose import default_camera, home_configuration
from .trajectory_table import trajectory_table

SCHEMA = {
    "robot": {"name", "urdf", "ee_frame", "lock", "features", "q0", "package_dirs"},
    "camera": {"eye", "target", "up", "fx", "fy", "u0", "v0", "skew", "width", "height",
               "rotation", "translation", "distance"},
    "unknowns": {"camera", "kinematics", "rotation_known", "square_pixels",
                 "principal_point_known", "skew_known", "known_b", "dynamics"},
    "estimates": {"seed", "intrinsics_error", "position_error", "angle_error_deg",
                  "translation_error", "dynamics"},
    "controller": {"kind", "mode", "gains", "servo_time_constant"},
    "trajectory": {"type", "radius", "radii", "period", "start_offset", "center", "goal",
                   "duration", "amplitude"},
    "run": {"duration", "timing", "control_period", "control_hz", "integrator_step",
            "torque_scale", "out"},
    "sensing": SENSING_KEYS,
    "vision": VISION_KEYS,
    "plant": {"damping", "armature", "friction", "inertia_error", "seed", "servo_lag"},
    "loop": {"predict_image", "observer_tau", "observer_bias", "torque_stop", "governor"},
}
GAIN_KEYS = {"alpha", "K", "K1", "Gamma_d", "Gamma_z", "Gamma_perp"}


def load_scenario_file(path: str, allow_outside: bool = False, vision=None) -> tuple[Scenario, dict]:
    """Read a TOML scenario; returns (scenario, run options {"controllers", "timing", "out"}).

    Paths in the file (``robot.urdf``, ``robot.package_dirs``, ``run.out``) are resolved
    against the file's folder and must stay below it unless ``allow_outside``.
    """
    import tomllib

    if not isinstance(path, str | os.PathLike) or len(str(path)) > MAX_STRING:
        raise ScenarioError("(file)", f"expected a path, got {short(path)}")
    if not os.path.isfile(path):
        raise RobotFileNotFound(path, "scenario file")
    if os.path.getsize(path) > MAX_FILE_BYTES:
        raise ScenarioError("(file)", f"larger than {MAX_FILE_BYTES} bytes")
    try:
        with open(path, "rb") as fh:
            text = fh.read(MAX_FILE_BYTES + 1).decode("utf-8")
        cfg = tomllib.loads(text)
    except UnicodeDecodeError as exc:
        raise ScenarioError("(file)", f"not UTF-8 text (byte {exc.start}); TOML is UTF-8") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("(file)", f"not valid TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError("(file)", "not valid TOML: nested too deeply") from None
    except OSError as exc:
        raise ScenarioError("(file)", f"cannot be read ({exc.strerror or exc})") from None
    return scenario_from_dict(cfg, base_dir=os.path.dirname(os.path.abspath(path)),
                              allow_outside=allow_outside, vision=vision)


def scenario_from_dict(cfg: dict, base_dir: str = ".", allow_outside: bool = False,
                       vision=None) -> tuple[Scenario, dict]:
    """Build a scenario from a parsed scenario table (see the module docstring).

    Every key is checked before use: a bad one raises :class:`ScenarioError` naming the key,
    what was given and what is valid; paths resolve against ``base_dir`` and stay below it
    unless ``allow_outside``; [vision] and ``vision``: :func:`.fields.vision_robot`.
    """
    _check_sections(cfg)
    robot = _robot(cfg.get("robot"), base_dir, allow_outside)
    q0, camera = _start_and_camera(cfg.get("robot"), cfg.get("camera", {}), robot)
    settings, marker, robot = vision_robot(cfg.get("vision"), vision, robot, camera, q0)
    image = _image_regressor(cfg.get("unknowns", {}), robot, camera)
    est = cfg.get("estimates", {})
    ctrl = cfg.get("controller", {})
    run_t = cfg.get("run", {})
    kind = _choice(ctrl, "controller", "kind", (*CONTROLLERS, "all"), "all")
    mode = _choice(ctrl, "controller", "mode", ("paper", "robust"), "robust")
    duration = _num(run_t, "run", "duration", 20.0, positive=True)
    trajectory, radius, period, offset = trajectory_table(cfg.get("trajectory", {}), robot, camera, q0, duration)
    over = _gain_overrides(ctrl)
    seed = _num(est, "estimates", "seed", 0, integer=True, lo=0, hi=2**63 - 1)
    ctrl_period, run_extra, sensing = _sensing_and_actuation(cfg, run_t)
    scenario = arm_scenario(
        robot, camera=camera, q0=q0, duration=duration, mode=mode,
        seed=seed, radius_px=radius, period=period, start_offset_px=offset,
        **_estimate_errors(est, cfg.get("unknowns", {})),
        image=image,
        control_period=ctrl_period,
        integrator_step=_num(run_t, "run", "integrator_step", integrator_step_for(ctrl_period),
                             positive=True),
        gains=None, trajectory=trajectory,
    )
    scenario = _with_gain_overrides(scenario, over)
    lead = _num(ctrl, "controller", "servo_time_constant", 0.0, nonnegative=True)
    scenario = scenario.with_(servo_time_constant=lead) if lead else scenario
    loop = loop_table(cfg.get("loop", {}), scenario.mode)
    scenario = scenario if loop is None else scenario.with_(loop=loop)
    check_run_size(scenario)
    options = {
        "controllers": list(CONTROLLERS) if kind == "all" else [kind],
        "timing": _choice(run_t, "run", "timing", ("sampled", "continuous"), "sampled"),
        "out": _path(run_t, "run", "out", base_dir, allow_outside),
        "run_extra": run_extra,
        "sensing": sensing,
        "vision": settings, "marker": marker,
        "plant": plant_table(cfg.get("plant", {})),
    }
    return scenario, options


def _check_sections(cfg) -> None:
    """Refuse a file that is not a table, an unknown section or an unknown key."""
    if not isinstance(cfg, dict):
        raise ScenarioError("(file)", f"must be a table, got {short(cfg)}")
    for section in cfg:
        if section not in SCHEMA:
            raise ScenarioError(short(section, 60)[1:-1], "unknown section",
                                ", ".join(f"[{s}]" for s in SCHEMA))
    for section, keys in SCHEMA.items():
        table = cfg.get(section, {})
        for key in SCHEMA["loop"] & set(table if isinstance(table, dict) else ()) - keys:
            raise ScenarioError(f"{section}.{key}", "an option of the loop, not of "
                                f"[{section}]", f"[loop] {key} = ...")
        _check_keys(section, table, keys)


def _robot(rob, base_dir: str, allow_outside: bool) -> RobotModel:
    """The [robot] table's arm: a built-in name or a URDF, its features, locks and meshes."""
    if not rob or ("name" in rob) == ("urdf" in rob):
        raise ScenarioError("robot", "give exactly one of 'name' or 'urdf'",
                            "name = 'panda' | urdf = 'path/to/arm.urdf'")
    source = _str(rob, "robot", "name") or _path(rob, "robot", "urdf", base_dir, allow_outside)
    features = _mat(rob, "robot", "features", (None, 3))
    if features is not None and not 1 <= features.shape[0] <= MAX_FEATURES:
        raise ScenarioError("robot.features", f"{features.shape[0]} points", f"1 to {MAX_FEATURES}")
    pkg = rob.get("package_dirs", [])
    if not isinstance(pkg, list):
        raise ScenarioError("robot.package_dirs", f"must be a list of folders, got {short(pkg)}")
    pkg = [_path({"d": d}, "robot", "package_dirs", base_dir, allow_outside) for d in pkg]
    return load_robot(source, ee_frame=_str(rob, "robot", "ee_frame"),
                      lock=_strings(rob, "robot", "lock"), features=features, package_dirs=pkg)


def _start_and_camera(rob, cam_t, robot: RobotModel) -> tuple[np.ndarray, PinholeCamera]:
    """``(q0, camera)``: the file's start pose, or the one chosen for the camera it places,
    or the home pose with a default camera looking at it."""
    q0 = _vec(rob, "robot", "q0", robot.nv)
    fixed = "rotation" in cam_t or "translation" in cam_t or ("eye" in cam_t and "target" in cam_t)
    if q0 is not None:
        q0 = robot.configuration(q0)
        return q0, _camera(cam_t, robot, q0)
    if fixed:  # the start pose is chosen for the camera the file places
        camera = _camera(cam_t, robot, None)
        return home_configuration(robot, camera=camera), camera
    q0 = home_configuration(robot)
    return q0, _camera(cam_t, robot, q0)


def _image_regressor(unk, robot: RobotModel, camera: PinholeCamera) -> ImageRegressor:
    """The [unknowns] table: which camera and kinematic parameters are estimated."""
    cam_kind = _choice(unk, "unknowns", "camera", ("generic", "declared"), "generic")
    if cam_kind == "generic":
        cpar = camera_generic()
    else:
        known_b = unk.get("known_b", [])
        if not isinstance(known_b, list) or not all(
                isinstance(i, int) and not isinstance(i, bool) and 0 <= i <= 2 for i in known_b):
            raise ScenarioError("unknowns.known_b", f"got {short(known_b)}",
                                "a list of entry indices 0, 1, 2 of b")
        cpar = camera_declared(camera, rotation_known=_bool(unk, "unknowns", "rotation_known", True),
                               square_pixels=_bool(unk, "unknowns", "square_pixels", False),
                               principal_point_known=_bool(unk, "unknowns", "principal_point_known", False),
                               skew_known=_bool(unk, "unknowns", "skew_known", True),
                               known_b=tuple(known_b))
    kin = unk.get("kinematics", "generic")
    if kin == "generic":
        kpar = kinematics_generic(robot)
    elif kin == "known":
        kpar = kinematics_known(robot)
    elif isinstance(kin, list) and all(isinstance(k, str) and len(k) <= MAX_STRING for k in kin):
        kpar = kinematics_declared(robot, kin)
    else:
        raise ScenarioError("unknowns.kinematics", f"got {short(kin)}",
                            "'generic', 'known', or a list like ['joint3.x', 'joint4']")
    return ImageRegressor(robot, cpar, kpar)


def _gain_overrides(ctrl) -> dict:
    """The [controller.gains] table, checked: ``{name: value}``."""
    if "gains" not in ctrl:
        return {}
    _check_keys("controller.gains", ctrl["gains"], GAIN_KEYS)
    return {k: _gain(ctrl["gains"], k) for k in ctrl["gains"]}


def _estimate_errors(est, unk) -> dict:
    """The [estimates] table's errors of the initial estimates (and [unknowns] dynamics,
    their coordinates), as :func:`arm_scenario` arguments."""
    return dict(errors=EstimateErrors(
        intrinsics=_num(est, "estimates", "intrinsics_error", 0.2, nonnegative=True),
        position=_num(est, "estimates", "position_error", 0.05, nonnegative=True),
        angle_deg=_num(est, "estimates", "angle_error_deg", 5.0, nonnegative=True),
        translation=_num(est, "estimates", "translation_error", 0.1, nonnegative=True),
        dynamics=_choice(est, "estimates", "dynamics", ("half", "zero"), "half"),
        coordinates=dynamic_coordinates(unk),
    ))


def _with_gain_overrides(scenario: Scenario, over: dict) -> Scenario:
    """The scenario with the file's gains over the scaled ones (checked against its sizes)."""
    if not over:
        return scenario
    robot, image = scenario.robot, scenario.image
    try:
        gains = Gains(**{**scenario.gains.__dict__, **over})
        gains.matrices(robot.nv, 2 * robot.n_features, scenario.dynamics.p, image.m1, image.m2)
    except InputError as exc:
        raise ScenarioError("controller.gains", str(exc)) from None
    return scenario.with_(gains=gains)


def _sensing_and_actuation(cfg: dict, run_t: dict) -> tuple[float, dict, dict]:
    """(control period [s], {"torque_scale": ...}, the [sensing] values), checked: bad values
    are a :class:`ScenarioError` naming the key (see :mod:`visadapt.experiments.realism`)."""
    if "control_hz" in run_t and "control_period" in run_t:
        raise ScenarioError("run.control_hz", "give control_hz or control_period, not both")
    if "control_hz" in run_t:
        hz = _num(run_t, "run", "control_hz", positive=True)
        try:
            period = control_period(hz)
        except InputError as exc:
            raise ScenarioError("run.control_hz", str(exc)) from None
    else:
        period = _num(run_t, "run", "control_period", 0.001, positive=True)
    extra = {}
    if "torque_scale" in run_t:
        extra["torque_scale"] = _num(run_t, "run", "torque_scale", positive=True, hi=10)
    sensing = dict(cfg.get("sensing", {}))
    try:
        sensor_model(**sensing)
    except InputError as exc:
        raise ScenarioError("sensing", str(exc)) from None
    except TypeError as exc:
        raise ScenarioError("sensing", f"bad value: {exc}") from None
    return period, extra, sensing


def _camera(cam_t, robot, q0) -> PinholeCamera:
    """The [camera] table as a camera; ``q0`` (None only for a camera fixed by the file) is
    the start pose a default camera or target looks at."""
    fx = _num(cam_t, "camera", "fx", 800.0, positive=True)
    width = _num(cam_t, "camera", "width", 640.0, positive=True, hi=100_000)
    height = _num(cam_t, "camera", "height", 480.0, positive=True, hi=100_000)
    cam_kw = dict(fy=_num(cam_t, "camera", "fy", None, positive=True), u0=_num(cam_t, "camera", "u0"),
                  v0=_num(cam_t, "camera", "v0"), skew=_num(cam_t, "camera", "skew", 0.0))
    try:
        if "rotation" in cam_t or "translation" in cam_t:
            if "eye" in cam_t:
                raise ScenarioError("camera", "give either eye/target or rotation/translation")
            return PinholeCamera(
                fx=fx, fy=cam_kw["fy"] or fx, u0=width / 2 if cam_kw["u0"] is None else cam_kw["u0"],
                v0=height / 2 if cam_kw["v0"] is None else cam_kw["v0"], skew=cam_kw["skew"],
                rotation=_mat(cam_t, "camera", "rotation", (3, 3), np.eye(3)),
                translation=_vec(cam_t, "camera", "translation", 3, np.zeros(3)),
                width=width, height=height)
        if "eye" in cam_t:
            target = _vec(cam_t, "camera", "target", 3)
            if target is None:
                target = robot.feature_positions(q0).mean(axis=0)
            return PinholeCamera.look_at(_vec(cam_t, "camera", "eye", 3), target,
                                         _vec(cam_t, "camera", "up", 3, np.array([0.0, 0.0, 1.0])),
                                         fx=fx, width=width, height=height, **cam_kw)
        return default_camera(robot, q0, _num(cam_t, "camera", "distance", None, positive=True),
                              fx=fx, width=int(width), height=int(height))
    except ScenarioError:
        raise
    except InputError as exc:
        raise ScenarioError("camera", str(exc)) from None


def _gain(table, key):
    """A gain override: a number, a list of numbers (diagonal) or a matrix."""
    v = table[key]
    if key == "alpha" or not isinstance(v, list):
        return _num(table, "controller.gains", key)
    if v and isinstance(v[0], list):
        return _mat(table, "controller.gains", key, (None, None))
    return _vec(table, "controller.gains", key)
