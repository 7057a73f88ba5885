"""``visadapt run``: a scenario file, or any URDF arm with no tuning, on visadapt's plant,
on MuJoCo or through the rendered marker (:mod:`visadapt.cli.main` registers it)."""

from __future__ import annotations

import difflib
import os
from dataclasses import replace

from ..errors import InputError
from ..laws.feature_rank import check_paper_law, rank_bound
from ..model.catalog import DEFAULT_EE_FRAMES, UnknownRobotName
from ..model.robot import load_robot
from .args import (
    NONNEGATIVE,
    POSITIVE,
    SEED,
    check_html,
    number,
    output_folder,
    precheck,
    save_options,
)
from .common import actuation, controller_names, run_and_report, sensor_settings, summary_table
from .vision_out import detector_line, save_frames, video_writer


def robot_name_hint(exc):
    """Shorten a :class:`visadapt.model.catalog.UnknownRobotName` message to close matches
    (``difflib``) and the arms visadapt is tested on, instead of every example-robot-data
    name; sets ``exc.suggestions`` and returns ``exc`` (same type)."""
    exc.suggestions = tuple(difflib.get_close_matches(exc.name, exc.available, n=3, cutoff=0.6))
    tested = [n for n in ("paper_3dof", *DEFAULT_EE_FRAMES) if n in exc.available]
    hint = ("did you mean " + " or ".join(f"'{s}'" for s in exc.suggestions) + "? "
            if exc.suggestions else "")
    exc.args = (f"unknown robot '{exc.name}': {hint}arms visadapt is tested on: "
                f"{', '.join(tested)} ({len(exc.available)} names in all: "
                "visadapt.model.catalog.robot_names()); or give --urdf PATH",)
    return exc


def load_robot_checked(source: str, **kwargs):
    """:func:`visadapt.model.robot.load_robot`; a mistyped example-robot-data name raises
    :class:`visadapt.model.catalog.UnknownRobotName` with close matches (:func:`robot_name_hint`)."""
    try:
        return load_robot(source, **kwargs)
    except UnknownRobotName as exc:
        raise robot_name_hint(exc) from None


def _scenario_ee_frame(path: str) -> bool:
    """Whether the scenario file sets [robot].ee_frame (it was read once already)."""
    import tomllib

    with open(path, "rb") as fh:
        return "ee_frame" in tomllib.load(fh).get("robot", {})


def ee_frame_note(robot, source: str, named_in: str | None) -> str:
    """One line naming the end-effector frame the feature points sit on and why it was chosen
    (``named_in``: where the user named it, e.g. "--ee-frame", or None)."""
    if named_in:
        why = f"from {named_in}"
    elif DEFAULT_EE_FRAMES.get(source) == robot.ee_frame:
        why = f"the tool frame known for '{source}'"
    else:
        why = "no tool frame known for this model: the last frame of the chain; choose with --ee-frame"
    return f"end-effector frame '{robot.ee_frame}' ({why})"


def add_plant_flags(p) -> None:
    """The ``--plant`` and ``--vision`` flags of ``visadapt run``."""
    g = p.add_argument_group("plant and vision in the loop (visadapt.servo, visadapt.vision)")
    g.add_argument("--plant", choices=("pinocchio", "mujoco"), default="pinocchio",
                   help="the simulated arm: pinocchio (visadapt's plant) or mujoco (the MuJoCo "
                        "twin of the same URDF, extra 'mujoco')")
    g.add_argument("--vision", choices=("aruco", "apriltag"), default=None,
                   help="measure through a rendered marker on the end effector, detected by "
                        "OpenCV (ArUco 4x4_50 or AprilTag 36h11; extra 'vision'); uses "
                        "--camera-hz (default 30) and --latency-frames")
    g.add_argument("--render", choices=("tag", "robot"), default=None,
                   help="with --vision: 'tag' warps the tag alone onto a blank frame (fast); "
                        "'robot' renders the arm, the marker and a floor with MuJoCo (the arm "
                        "can hide the marker); default tag")
    g.add_argument("--dictionary", default=None, metavar="NAME",
                   help="the marker's dictionary (default 4x4_50 for aruco, apriltag_36h11 "
                        "for apriltag; e.g. 6x6_250)")
    g.add_argument("--image-noise", type=NONNEGATIVE, default=0.0,
                   help="Gaussian noise on the rendered frames [grey levels of 255]")
    g.add_argument("--marker-side", type=POSITIVE, default=0.08, help="marker side [m]")
    g.add_argument("--marker-standoff", type=float, default=None, metavar="M",
                   help="the marker's centre M [m] from the feature point towards the camera "
                        "(default 0.12 with --render robot: clear of the hand; 0 with tag)")
    g.add_argument("--exposure", type=NONNEGATIVE, default=0.0, metavar="S",
                   help="--render robot: motion blur over an exposure of S seconds")
    g.add_argument("--exposure-noise", type=NONNEGATIVE, default=0.0, metavar="FRACTION",
                   help="--render robot: per-frame gain noise (relative std), seeded")
    g.add_argument("--hide-frames", type=float, default=0.0, metavar="FRACTION",
                   help="fraction of camera frames with the marker hidden (lost frames)")
    g.add_argument("--video", default=None, metavar="FILE.mp4",
                   help="with --vision: write the rendered frames (one file per law: "
                        "FILE_<law>.mp4 with several)")
    g = p.add_argument_group("what a real arm has and the model lacks (visadapt.sim.imperfections)")
    g.add_argument("--plant-damping", type=NONNEGATIVE, default=None, metavar="N_M_S",
                   help="viscous damping of every joint [N m s/rad] (--plant mujoco)")
    g.add_argument("--plant-armature", type=NONNEGATIVE, default=None, metavar="KG_M2",
                   help="rotor inertia added to every joint [kg m^2] (--plant mujoco)")
    g.add_argument("--plant-friction", type=NONNEGATIVE, default=None, metavar="N_M",
                   help="dry (Coulomb) friction of every joint [N m] (--plant mujoco)")
    g.add_argument("--plant-inertia-error", type=number(float, lo=0.0, hi=0.9), default=None,
                   metavar="FRACTION", help="every body's mass and inertia scaled by a seeded "
                   "random factor in [1 - F, 1 + F] (--plant mujoco)")
    g.add_argument("--plant-seed", type=SEED, default=None, help="seed of --plant-inertia-error")
    g.add_argument("--servo-lag", type=NONNEGATIVE, default=None, metavar="SECONDS",
                   help="time constant of the velocity servo executing the kinematic law's "
                        "commands [s] (0: ideal; either plant)")
    g.add_argument("--servo-time-constant", type=NONNEGATIVE, default=None, metavar="SECONDS",
                   help="the velocity servo's time constant the kinematic law's command leads "
                        "[s] (robust mode; 0: an ideal servo, eq. 39 exactly; default: the "
                        "scenario file's, else 0)")


def vision_from_args(args, file_settings=None):
    """The run's :class:`~visadapt.vision.VisionSettings`: the scenario file's ``[vision]``
    table (or the defaults of ``--vision``) with the flags given over it; None without vision."""
    from ..vision import VisionSettings

    marker_features = getattr(args, "features", None) == "marker"
    if not args.vision and file_settings is None:
        for flag, value in (("--render", args.render), ("--video", args.video),
                            ("--dictionary", args.dictionary), ("--features marker", marker_features)):
            if value:
                raise InputError(f"{flag} needs --vision aruco|apriltag")
        return None
    base = file_settings or VisionSettings(detector=args.vision)
    over = {}
    if args.vision and args.vision != base.detector:
        over.update(detector=args.vision, dictionary=None)
    flags = {"render": (args.render, None), "dictionary": (args.dictionary, None),
             "noise": (args.image_noise, 0.0), "marker_side": (args.marker_side, 0.08),
             "standoff": (args.marker_standoff, None), "exposure": (args.exposure, 0.0),
             "exposure_noise": (args.exposure_noise, 0.0), "camera_hz": (args.camera_hz, None),
             "drop": (args.hide_frames, 0.0), "seed": (args.sensor_seed, 0)}
    over.update({k: v for k, (v, default) in flags.items() if v != default})
    if file_settings is None or args.latency_frames:
        over["latency_frames"] = args.latency_frames
    if marker_features:
        over["features"] = "marker"
    return replace(base, **over)


_IMPERFECTION_FLAGS = {"damping": "plant_damping", "armature": "plant_armature",
                       "friction": "plant_friction", "inertia_error": "plant_inertia_error",
                       "seed": "plant_seed", "servo_lag": "servo_lag"}


def plant_imperfections(args, file_plant: dict | None = None):
    """The :class:`~visadapt.sim.imperfections.PlantImperfections` of the ``--plant-*`` and
    ``--servo-lag`` flags over the scenario file's ``[plant]`` values; the mechanical ones
    need ``--plant mujoco`` (a typed error otherwise)."""
    from ..sim.imperfections import PlantImperfections

    values = dict(file_plant or {})
    for key, flag in _IMPERFECTION_FLAGS.items():
        if getattr(args, flag, None) is not None:
            values[key] = getattr(args, flag)
    imp = PlantImperfections(**values)
    if imp.mechanical and args.plant != "mujoco":
        raise InputError("--plant-damping/-armature/-friction/-inertia-error (or the file's "
                         "[plant] values) are options of the MuJoCo plant: add --plant mujoco")
    return imp


def _run_plant_or_vision(args, sc, controllers, out, timing, imperfections, vision=None, marker=None,
                         sensors=None):
    """``visadapt run --plant/--vision``: each law through
    :func:`visadapt.experiments.servo_runs.run_scenario` (``sensors``: the simulated camera's
    realism on a plant without ``--vision``)."""
    from ..experiments.servo_runs import run_scenario

    if timing != "sampled":
        raise InputError("--plant mujoco and --vision run the sampled controller (drop --continuous)")
    if vision is not None and (args.noise_px or args.quantize or args.velocity != "model"):
        raise InputError("with --vision the measurement is the detector's: use --image-noise, "
                         "not --noise-px/--quantize/--velocity")
    videos = html_paths(args.video, controllers) if args.video else {}
    results, rows = {}, []
    for kind in controllers:
        writer = video_writer(videos[kind], sc.camera, vision.camera_hz) if kind in videos else None
        try:
            res = run_scenario(sc, kind, plant=args.plant, vision=vision, marker=marker,
                               on_frame=writer, progress=not args.quiet,
                               imperfections=imperfections,
                               sensors=None if vision is not None else sensors)
        except BaseException:
            if writer is not None:
                writer.discard()
            raise
        if writer is not None:
            writer.close()
        with args.guard.during("saving"):
            res.save(out.sub(kind), **save_options(args))
            if vision is not None:
                save_frames(res, out.sub(kind))
        rows.append(res.summary())
        out.note_status(kind, rows[-1]["status"])
        results[kind] = res
        if vision is not None:
            print(f"{kind}: " + detector_line(res.metadata["vision"]))
        if writer is not None:
            print(f"video ({kind}): {os.path.abspath(videos[kind])} ({writer.frames} frames)")
    print(summary_table(rows))
    print(f"results in {out.path}/<controller>/(summary.json, result.npz)")
    return results


def cmd_run(args) -> int:
    """``visadapt run``: a scenario file, or any arm with scaled gains and wrong estimates;
    writes one folder per law (and ``--html`` animations). Returns the exit code: the worst
    law's (:mod:`visadapt.cli.outcome`: 0 ok, 3 degraded, 4 aborted)."""
    sc, opts = _scenario_from_file(args) if args.scenario else _scenario_for_arm(args)
    vision = opts["vision"] if args.scenario else vision_from_args(args)
    marker = opts.get("marker")
    if vision is not None and marker is None:
        from ..experiments.servo_runs import marker_scenario

        sc, marker = marker_scenario(sc, vision, opts.get("rebuild"))
    check_paper_law(sc.robot, sc.mode)  # paper mode on points it cannot run: one line, exit 2
    controllers = controller_names(args.controller) if args.controller else (opts["controllers"] or
                                                                         controller_names("all"))
    timing = "continuous" if args.continuous else opts["timing"]
    sc = actuation(sc, args, opts.get("run_extra"))
    if args.servo_time_constant is not None:  # InvalidGain / InvalidTiming: one line, exit 2
        sc = sc.with_(servo_time_constant=args.servo_time_constant)
    sensors = sensor_settings(args, opts.get("sensing"))
    # --vision: the marker camera's frames are timestamped and held at any rate (servo loop)
    precheck(sc, controllers, sensors=None if vision else sensors)
    html = check_html(args.html)
    imperfections = plant_imperfections(args, opts.get("plant"))
    print(f"{sc.name}: n = {sc.robot.nv} DOF, {sc.robot.n_features} feature point(s), "
          f"m1 = {sc.image.m1}, m2 = {sc.image.m2}, p = {sc.dynamics.p}; law mode {sc.mode}, "
          f"timing mode {timing}, "
          f"{sc.duration:g} s, control {1e3 * sc.control_period:g} ms")
    print(_points_note(sc))
    source = args.robot or args.urdf or getattr(sc.robot, "name", "")
    named_in = ("--ee-frame" if args.ee_frame else
                "the scenario file" if args.scenario and _scenario_ee_frame(args.scenario) else None)
    print(ee_frame_note(sc.robot, source, named_in))
    with output_folder(args, opts["out"] or os.path.join("out", sc.name)) as out:
        if args.plant != "pinocchio" or vision is not None:
            results = _run_plant_or_vision(args, sc, controllers, out, timing, imperfections,
                                           vision, marker, sensors)
        else:
            results = run_and_report(sc, controllers, out, timing, not args.no_plots,
                                      progress=not args.quiet, sensors=sensors, guard=args.guard,
                                      save_kw=save_options(args),
                                      run_kw={"servo_lag": imperfections.servo_lag})
    if html or args.meshcat:
        _show(args, sc, results, controllers, html)
    return out.exit_code


def _scenario_from_file(args):
    """``(scenario, run options)`` of ``--scenario FILE.toml``, with ``--duration`` and
    ``--mode`` over the file's."""
    from ..experiments.scenarios.config import load_scenario_file

    if args.robot or args.urdf:
        raise InputError("give --scenario or --robot/--urdf, not both")
    if args.package_dirs:
        raise InputError("--package-dirs goes into the scenario file: [robot] package_dirs")
    sc, opts = load_scenario_file(args.scenario, allow_outside=args.allow_outside_paths,
                                  vision=lambda file_settings: vision_from_args(args, file_settings))
    if args.duration is not None or args.mode is not None:
        sc = sc.with_(duration=sc.duration if args.duration is None else args.duration,
                      mode=args.mode or sc.mode)
    return sc, opts


def _scenario_for_arm(args):
    """``(scenario, run options)`` of ``--robot NAME`` or ``--urdf PATH``: scaled gains, wrong
    estimates, and a start pose the drives can hold under ``--torque-scale``."""
    from ..experiments.realism import control_period, integrator_step_for
    from ..experiments.scenarios.generic import arm_scenario
    from ..experiments.scenarios.points import feature_points
    from ..experiments.scenarios.start_pose import start_for_torque_scale

    if bool(args.robot) == bool(args.urdf):
        raise InputError("give one of --robot NAME, --urdf PATH or --scenario FILE.toml")
    if args.urdf and not args.ee_frame:
        raise InputError("--urdf needs --ee-frame NAME (the frame carrying the feature points)")
    marker = args.features == "marker"  # the marker's corners, placed once the camera is known
    features = feature_points(args.features) if args.features and not marker else [[0.0, 0.0, 0.1]]
    robot = load_robot_checked(args.robot or args.urdf, ee_frame=args.ee_frame,
                               lock=args.lock, features=features,
                               package_dirs=args.package_dirs or ())

    period = control_period(args.control_hz) or 0.001
    kw = dict(duration=20.0 if args.duration is None else args.duration,
              mode=args.mode or "robust", seed=args.seed, control_period=period,
              integrator_step=integrator_step_for(period))
    sc = arm_scenario(robot, **kw)
    q0 = start_for_torque_scale(robot, sc.q0, args.torque_scale, args.seed)
    if q0 is not sc.q0:
        print("start pose: the default one's gravity exceeds the scaled effort limits; "
              "starting from a pose the drives can hold")
        sc = arm_scenario(robot, q0=q0, **kw)
    return sc, {"controllers": None, "timing": "sampled", "out": None,
                "rebuild": lambda r: arm_scenario(r, camera=sc.camera, q0=sc.q0, **kw)}


def _show(args, sc, results, controllers, html) -> None:
    """``--html`` recordings (one per law) and the ``--meshcat`` live view of the first law."""
    from ..viz import viewer

    if html:
        for kind, path in html_paths(html, controllers).items():
            res = results[kind]
            with args.guard.during("saving"):
                viewer.record_html(sc.robot, sc.camera, res.t, res.q, res.x, res.x_d, path,
                                   camera_estimated=sc.camera_estimated)
            print(f"animation ({kind}): {os.path.abspath(path)}")
    if args.meshcat:
        res = results[controllers[0]]
        print("Meshcat key: " + viewer.legend_text(sc.camera_estimated is not None))
        print(f"Meshcat: playing {controllers[0]}"
              + (f" (the first of {len(controllers)} laws; choose with --controller)"
                 if len(controllers) > 1 else ""))
        viewer.show_live(sc.robot, sc.camera, res.t, res.q, res.x, res.x_d,
                         camera_estimated=sc.camera_estimated, host=args.meshcat_host,
                         setup_guard=lambda: args.guard.during("saving"))


def _points_note(sc) -> str:
    """One line: the reference and the target the feature points get."""
    target = getattr(sc.trajectory, "target", sc.trajectory)
    kind = {"PoseTrajectory": "the image of a rigid motion (pose)", "Circle": "a pixel circle"}
    what = kind.get(type(target).__name__, type(target).__name__)
    ls = sc.mode == "robust" and sc.robust.least_squares
    ref = (f"least-squares reference (2N = {2 * sc.robot.n_features} > rank {rank_bound(sc.robot)}"
           " of J*^; outside Theorem 1)" if ls else "eq. 22's reference")
    return f"target: {what}; {ref}"


def html_paths(path: str, controllers: list[str]) -> dict[str, str]:
    """Where ``--html FILE`` records each law: FILE itself for one law, FILE_<law>.html each
    for several."""
    if len(controllers) == 1:
        return {controllers[0]: path}
    stem, ext = os.path.splitext(path)
    return {kind: f"{stem}_{kind}{ext or '.html'}" for kind in controllers}
