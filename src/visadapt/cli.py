"""Command line: ``visadapt paper | run | sweep | bench`` (``visadapt COMMAND --help``).

Bad input (a :class:`visadapt.errors.VisadaptError`) prints one line and exits with 2;
``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import difflib
import json
import os
import sys

from .cliargs import (
    FINITE,
    POSITIVE,
    SEED,
    OneLineParser,
    add_output_flags,
    check_html,
    nothing,
    one_line_warnings,
    output_folder,
    precheck,
    save_options,
)

CONTROLLER_CHOICES = ("inverse-jacobian", "transpose-jacobian", "kinematic", "all")
DESCRIPTION = ("visadapt: passivity-based adaptive visual servoing (H. Wang) for any URDF arm "
               "with a fixed, uncalibrated camera.")
EPILOG = ("commands: paper (reproduce the paper), run (any arm or a scenario file), sweep "
          "(robustness map), envelope (camera and drive limits a law survives), bench (timings). "
          "'visadapt COMMAND --help' lists each command's options with their defaults.")


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Appends '(default: ...)' to every option help that has a meaningful default and does
    not already name it (None, False and suppressed defaults are not shown)."""

    def _get_help_string(self, action):
        text = action.help or ""
        d = action.default
        if (d is None or d is False or d is argparse.SUPPRESS or "%(default)" in text
                or "default" in text.lower() or not action.option_strings):
            return text
        return text + " (default: %(default)s)"


def robot_name_hint(exc):
    """Shorten a :class:`visadapt.robot.UnknownRobotName` message to close matches
    (``difflib``) and the arms visadapt is tested on, instead of every example-robot-data
    name; sets ``exc.suggestions`` and returns ``exc`` (same type)."""
    from .robot import DEFAULT_EE_FRAMES

    exc.suggestions = tuple(difflib.get_close_matches(exc.name, exc.available, n=3, cutoff=0.6))
    tested = [n for n in ("paper_3dof", *DEFAULT_EE_FRAMES) if n in exc.available]
    hint = ("did you mean " + " or ".join(f"'{s}'" for s in exc.suggestions) + "? "
            if exc.suggestions else "")
    exc.args = (f"unknown robot '{exc.name}': {hint}arms visadapt is tested on: "
                f"{', '.join(tested)} ({len(exc.available)} names in all: "
                "visadapt.robot.robot_names()); or give --urdf PATH",)
    return exc


def load_robot_checked(source: str, **kwargs):
    """:func:`visadapt.robot.load_robot`; a mistyped example-robot-data name raises
    :class:`visadapt.robot.UnknownRobotName` with close matches (:func:`robot_name_hint`)."""
    from .robot import UnknownRobotName, load_robot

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
    from .robot import DEFAULT_EE_FRAMES

    if named_in:
        why = f"from {named_in}"
    elif DEFAULT_EE_FRAMES.get(source) == robot.ee_frame:
        why = f"the tool frame known for '{source}'"
    else:
        why = "no tool frame known for this model: the last frame of the chain; choose with --ee-frame"
    return f"end-effector frame '{robot.ee_frame}' ({why})"


def _controllers(choice: str) -> list[str]:
    return list(CONTROLLER_CHOICES[:3]) if choice == "all" else [choice]


def _floats(text: str, name: str, n: int | None = None) -> list[float]:
    from .errors import InputError

    try:
        vals = [float(v) for v in text.replace(" ", "").split(",") if v]
    except ValueError as exc:
        raise InputError(f"{name}: expected comma-separated numbers, got '{text}'") from exc
    if n is not None and len(vals) != n:
        raise InputError(f"{name}: expected {n} comma-separated numbers, got {len(vals)}")
    return vals


def summary_table(rows: list[dict]) -> str:
    """Fixed-width table of summary.json rows (columns as wide as their widest entry).

    ``|Δx(0)| task`` is the initial error against the task's desired trajectory
    (``task_initial_error_px``): in robust mode the reference the law tracks starts at the
    current image point, so its own initial error (``initial_error_px``) is about 0.
    """
    head = ("controller", "|Δx(0)| task px", "final px", "RMS last 5 s px", "max px",
            "max|τ| N m", "min σ(Ĵ*)", "wall s", "status")

    def f(v, fmt):
        return "-" if v is None or (isinstance(v, float) and v != v) else format(v, fmt)

    table = []
    for s in rows:
        tau = s.get("max_abs_torque")
        tau_s = "-" if not tau or any(v is None for v in tau) else f"{max(tau):.1f}"
        e0 = s.get("task_initial_error_px")
        e0 = s["initial_error_px"] if e0 is None else e0
        table.append((s["controller"], f(e0, ".2f"), f(s["final_error_px"], ".3f"),
                      f(s["rms_error_last_5s_px"], ".3f"), f(s["max_error_px"], ".2f"), tau_s,
                      f(s["min_sigma_Jstar_hat"], ".1f"), f(s["wall_time_s"], ".2f"), s["status"]))
    widths = [max([len(h)] + [len(str(r[i])) for r in table]) for i, h in enumerate(head)]

    def line(vals):
        cells = [f"{v:<{w}}" if i in (0, len(vals) - 1) else f"{v:>{w}}"
                 for i, (v, w) in enumerate(zip(vals, widths, strict=True))]
        return "  ".join(cells).rstrip()

    return "\n".join([line(head)] + [line(r) for r in table])


def _sensors(args, file_sensing: dict | None = None):
    """SensorModel from the camera and lost-frame flags (:mod:`visadapt.realism`); a scenario
    file's ``[sensing]`` values fill in the flags left at their defaults."""
    from . import realism

    f = dict(file_sensing or {})

    def pick(flag, key, default):
        value = getattr(args, flag, default)
        return f.get(key, default) if value == default or value is None else value

    return realism.sensor_model(
        noise_px=pick("noise_px", "noise_px", 0.0), quantize=pick("quantize", "quantize", False),
        camera_hz=pick("camera_hz", "camera_hz", None),
        latency_frames=pick("latency_frames", "latency_frames", 0),
        velocity=pick("velocity", "velocity", "model"),
        velocity_filter=pick("velocity_filter", "velocity_filter", None),
        dropout=pick("dropout", "dropout", 0.0), dropout_burst=pick("dropout_burst",
                                                                    "dropout_burst", None),
        seed=pick("sensor_seed", "seed", 0))


def _add_sensor_flags(p) -> None:
    from . import realism

    g = p.add_argument_group("camera realism (sampled timing only)")
    g.add_argument("--noise-px", type=float, default=0.0, help="pixel noise sigma [px]")
    g.add_argument("--quantize", action="store_true", help="round pixels to integers")
    g.add_argument("--camera-hz", type=POSITIVE, default=None,
                   help="camera frame rate [Hz], any value (frames timestamped and held; "
                        "default: a frame at every control step)")
    g.add_argument("--latency-frames", type=int, default=0, help="camera latency [frames]")
    g.add_argument("--velocity", choices=("model", "difference"), default="model",
                   help="image velocity: true model, or filtered difference of measurements")
    g.add_argument("--sensor-seed", type=SEED, default=0, help="seed of the pixel noise")
    realism.add_flags(p)


def _actuation(sc, args, file_run: dict | None = None):
    """``sc`` with ``--control-hz`` (or the file's ``[run] control_hz``) and
    ``--torque-scale`` (``[run] torque_scale``) applied (:mod:`visadapt.realism`)."""
    from . import realism

    f = file_run or {}
    hz = args.control_hz if getattr(args, "control_hz", None) is not None else f.get("control_hz")
    period = realism.control_period(hz)
    if period is not None:
        sc = sc.with_(control_period=period,
                      integrator_step=realism.integrator_step_for(period, sc.integrator_step))
    scale = (args.torque_scale if getattr(args, "torque_scale", None) is not None
             else f.get("torque_scale"))
    return realism.scale_torque_limits(sc, scale)


def _run_and_report(scenario, controllers, out, timing, plots, progress, title_prefix="",
                    sensors=None, strict=None, guard=None, save_kw=None):
    """Run each law, save it into ``out`` (an entered :class:`visadapt.outputs.OutputFolder`)
    and print the summary table. Under ``guard`` a SIGINT/SIGTERM stops the law in progress,
    saves its partial result (status "interrupted: ...") and raises Interrupted."""
    from .interrupts import SignalGuard
    from .scenarios.base import run, true_values

    guard = guard or SignalGuard()
    results, rows = {}, []
    ctrl_kw = {} if strict is None else {"strict": True, "rank_threshold": strict}
    for kind in controllers:
        with guard.during("simulating"):
            res = run(scenario, kind, timing=timing, progress=progress, sensors=sensors,
                      controller_options=ctrl_kw, wrap=guard.wrap)
        interrupted = guard.mark(res)
        folder = out.sub(kind)
        with guard.during("saving") if not interrupted else nothing():
            res.save(folder, **(save_kw or {}))
            summary = res.summary()
            rows.append(summary)
            results[kind] = res
            if plots and not interrupted:
                from .plots import controller_figures

                controller_figures(res, folder, true_values(scenario), title=f"{title_prefix}{kind}:")
        if interrupted:
            print(summary_table(rows))
            print(f"partial result of {kind} saved in {folder}", file=sys.stderr)
            guard.check()
    with guard.during("saving"):
        if plots and len(results) > 1:
            from .plots import comparison_figure

            comparison_figure(results, os.path.join(out.path, "comparison.png"))
    print(summary_table(rows))
    print(f"results in {out.path}/<controller>/(summary.json, result.npz"
          + (", *.png)" if plots else ")"))
    return results


# -- commands ---------------------------------------------------------------------------------


def cmd_paper(args) -> int:
    """``visadapt paper``: the paper's 3-DOF case with its gains and estimates (Sec. IV);
    writes one folder per law into ``--out``. Returns the exit code (0)."""
    from .scenarios.paper import paper_scenario

    q0 = None if args.q0 is None else _floats(args.q0, "--q0", 3)
    sc = paper_scenario(q0=q0, duration=args.duration, mode=args.mode, d_c_hat=args.d_c_hat)
    print(f"paper case: a_z = {list(sc.image.names_z)}, a_z_perp = {list(sc.image.names_perp)}, "
          f"a_d = {list(sc.dynamics.names)}; law mode {args.mode}, timing mode "
          f"{'continuous' if args.continuous else 'sampled (5 ms zero-order hold, RK4 1 ms)'}, "
          f"{args.duration:g} s")
    controllers = _controllers(args.controller)
    sc = _actuation(sc, args)
    sensors = _sensors(args)
    precheck(sc, controllers, sensors=sensors)
    with output_folder(args, os.path.join("out", "paper")) as out:
        _run_and_report(sc, controllers, out, "continuous" if args.continuous else "sampled",
                        not args.no_plots, progress=not args.quiet, sensors=sensors,
                        strict=args.strict, guard=args.guard, save_kw=save_options(args))
    return 0


def _features(text: str):
    """'N' (N points spread on the end effector) or 'x,y,z;x,y,z' offsets [m]."""
    from .errors import InputError

    if ";" not in text and "," not in text:
        try:
            n = int(text)
        except ValueError as exc:
            raise InputError(f"--features: expected N or 'x,y,z;...', got '{text}'") from exc
        if n < 1:
            raise InputError("--features: N must be >= 1")
        # markers on a plate on the end effector, up to 15 cm apart (closer points leave
        # J*^ of a multi-point pattern badly conditioned)
        base = [[0.0, 0.0, 0.1], [0.15, 0.0, 0.05], [0.0, 0.15, 0.0], [-0.15, 0.0, 0.05],
                [0.0, -0.15, 0.0], [0.1, 0.1, 0.1], [-0.1, -0.1, 0.1], [0.0, 0.0, -0.05]]
        if n > len(base):
            raise InputError(f"--features: at most {len(base)} automatic points; give offsets")
        return base[:n]
    return [_floats(p, "--features", 3) for p in text.split(";") if p.strip()]


def cmd_run(args) -> int:
    """``visadapt run``: a scenario file, or any arm with scaled gains and wrong estimates;
    writes one folder per law (and ``--html`` animations). Returns the exit code (0)."""
    from .errors import InputError
    from .scenarios.config import load_scenario_file
    from .scenarios.generic import arm_scenario

    if args.scenario:
        if args.robot or args.urdf:
            raise InputError("give --scenario or --robot/--urdf, not both")
        if args.package_dirs:
            raise InputError("--package-dirs goes into the scenario file: [robot] package_dirs")
        sc, opts = load_scenario_file(args.scenario, allow_outside=args.allow_outside_paths)
        if args.duration is not None or args.mode is not None:
            sc = sc.with_(duration=sc.duration if args.duration is None else args.duration,
                          mode=args.mode or sc.mode)
    else:
        if bool(args.robot) == bool(args.urdf):
            raise InputError("give one of --robot NAME, --urdf PATH or --scenario FILE.toml")
        if args.urdf and not args.ee_frame:
            raise InputError("--urdf needs --ee-frame NAME (the frame carrying the feature points)")
        features = _features(args.features) if args.features else [[0.0, 0.0, 0.1]]
        robot = load_robot_checked(args.robot or args.urdf, ee_frame=args.ee_frame,
                                   lock=args.lock, features=features,
                                   package_dirs=args.package_dirs or ())
        from .realism import control_period, integrator_step_for

        period = control_period(args.control_hz) or 0.001
        sc = arm_scenario(robot, duration=20.0 if args.duration is None else args.duration,
                          mode=args.mode or "robust", seed=args.seed, control_period=period,
                          integrator_step=integrator_step_for(period))
        opts = {"controllers": None, "timing": "sampled", "out": None}
    controllers = _controllers(args.controller) if args.controller else (opts["controllers"] or
                                                                         _controllers("all"))
    timing = "continuous" if args.continuous else opts["timing"]
    sc = _actuation(sc, args, opts.get("run_extra"))
    sensors = _sensors(args, opts.get("sensing"))
    precheck(sc, controllers, sensors=sensors)
    html = check_html(args.html)
    print(f"{sc.name}: n = {sc.robot.nv} DOF, {sc.robot.n_features} feature point(s), "
          f"m1 = {sc.image.m1}, m2 = {sc.image.m2}, p = {sc.dynamics.p}; law mode {sc.mode}, "
          f"timing mode {timing}, "
          f"{sc.duration:g} s, control {1e3 * sc.control_period:g} ms")
    source = args.robot or args.urdf or getattr(sc.robot, "name", "")
    named_in = ("--ee-frame" if args.ee_frame else
                "the scenario file" if args.scenario and _scenario_ee_frame(args.scenario) else None)
    print(ee_frame_note(sc.robot, source, named_in))
    with output_folder(args, opts["out"] or os.path.join("out", sc.name)) as out:
        results = _run_and_report(sc, controllers, out, timing, not args.no_plots,
                                  progress=not args.quiet, sensors=sensors, guard=args.guard,
                                  save_kw=save_options(args))
    if html or args.meshcat:
        from . import viz

        if html:
            for kind, path in html_paths(html, controllers).items():
                res = results[kind]
                with args.guard.during("saving"):
                    viz.record_html(sc.robot, sc.camera, res.t, res.q, res.x, res.x_d, path,
                                    camera_estimated=sc.camera_estimated)
                print(f"animation ({kind}): {os.path.abspath(path)}")
        if args.meshcat:
            res = results[controllers[0]]
            print("Meshcat key: " + viz.legend_text(sc.camera_estimated is not None))
            print(f"Meshcat: playing {controllers[0]}"
                  + (f" (the first of {len(controllers)} laws; choose with --controller)"
                     if len(controllers) > 1 else ""))
            viz.show_live(sc.robot, sc.camera, res.t, res.q, res.x, res.x_d,
                          camera_estimated=sc.camera_estimated, host=args.meshcat_host)
    return 0


def html_paths(path: str, controllers: list[str]) -> dict[str, str]:
    """Where ``--html FILE`` records each law: FILE itself for one law, FILE_<law>.html each
    for several."""
    if len(controllers) == 1:
        return {controllers[0]: path}
    stem, ext = os.path.splitext(path)
    return {kind: f"{stem}_{kind}{ext or '.html'}" for kind in controllers}


def build_parser() -> argparse.ArgumentParser:
    """The ``visadapt`` argument parser with its subcommands (every flag documented,
    ``tests/test_cli_help.py``); bad flags are one typed line (:class:`cliargs.OneLineParser`)."""
    from . import __version__

    p = OneLineParser(prog="visadapt", description=DESCRIPTION, epilog=EPILOG,
                      formatter_class=HelpFormatter)
    p.add_argument("--version", action="version", version=f"visadapt {__version__}",
                   help="print the version and exit")
    p.add_argument("--debug", action="store_true", help="show tracebacks instead of one-line errors")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    pp = sub.add_parser("paper", help="reproduce the paper's simulation (Figs. 2-7)")
    pp.add_argument("--controller", choices=CONTROLLER_CHOICES, default="all",
                    help="which law(s) to run: one, or all three")
    pp.add_argument("--duration", type=POSITIVE, default=30.0, help="simulated time [s]")
    pp.add_argument("--continuous", action="store_true",
                    help="timing mode 'continuous': the controller at every RK4 stage "
                    "(default: timing mode 'sampled', 5 ms zero-order hold, RK4 1 ms)")
    pp.add_argument("--mode", choices=("paper", "robust"), default="paper",
                    help="law mode: paper = the published laws; robust = the measures of "
                    "README 'Robust mode'")
    pp.add_argument("--q0", default=None,
                    help="initial joint angles 'q1,q2,q3' [rad] (default: the paper's pi/3,pi/4,-pi/3)")
    pp.add_argument("--d-c-hat", type=FINITE, default=3.2, help="initial estimate of d_C [m]")
    pp.add_argument("--out", default=None, help="output folder (default: out/paper)")
    pp.add_argument("--no-plots", action="store_true", help="write no figures (summary.json and result.npz only)")
    pp.add_argument("--quiet", action="store_true", help="no progress bar")
    pp.add_argument("--strict", type=POSITIVE, default=None, metavar="SIGMA",
                    help="abort when sigma_min(J*^) < SIGMA [px m/rad] (strict rank mode)")
    _add_sensor_flags(pp)
    add_output_flags(pp)
    pp.set_defaults(func=cmd_paper)

    pr = sub.add_parser("run", help="run a scenario file, or any URDF arm with no tuning")
    pr.add_argument("--scenario", metavar="FILE.toml",
                    help="scenario file (TOML): every key is listed in docs/scenario.md; "
                    "example: examples/panda.toml")
    pr.add_argument("--allow-outside-paths", action="store_true",
                    help="let paths in the scenario file point outside its folder")
    pr.add_argument("--robot", help="example-robot-data name (panda, ur5, ...) or paper_3dof")
    pr.add_argument("--urdf", help="path to a URDF (with --ee-frame)")
    pr.add_argument("--ee-frame", help="end-effector frame carrying the feature points "
                    "(default: the arm's known tool frame, else the last frame of the chain)")
    pr.add_argument("--lock", nargs="*", default=None, metavar="JOINT",
                    help="joints to lock at their neutral position (default: the grippers of "
                    "panda and z1, mimic joints and joints off the end-effector chain)")
    pr.add_argument("--package-dirs", nargs="*", default=None, metavar="DIR",
                    help="folders resolving package:// mesh paths (default: the URDF's folder)")
    pr.add_argument("--features", help="N points, or offsets 'x,y,z;x,y,z' in the EE frame [m] "
                    "(default: one point 10 cm along the tool's z axis)")
    pr.add_argument("--controller", choices=CONTROLLER_CHOICES, default=None,
                    help="which law(s) to run (default: the scenario file's, else all)")
    pr.add_argument("--duration", type=POSITIVE, default=None,
                    help="simulated time [s] (default: the scenario file's, else 20)")
    pr.add_argument("--mode", choices=("paper", "robust"), default=None,
                    help="law mode: robust or paper (the published laws) (default: the scenario "
                    "file's, else robust)")
    pr.add_argument("--seed", type=SEED, default=0, help="seed of the wrong initial estimates")
    pr.add_argument("--continuous", action="store_true",
                    help="timing mode 'continuous': the controller at every RK4 stage (default: "
                    "timing mode 'sampled', zero-order hold at the control period)")
    pr.add_argument("--out", default=None,
                    help="output folder (default: the scenario file's, else out/<scenario name>)")
    pr.add_argument("--no-plots", action="store_true", help="write no figures (summary.json and result.npz only)")
    pr.add_argument("--html", default=None, metavar="FILE.html",
                    help="record a self-contained Meshcat animation; with several laws one file "
                    "per law, FILE_<law>.html")
    pr.add_argument("--meshcat", action="store_true",
                    help="play the run live in Meshcat (the first law run)")
    pr.add_argument("--meshcat-host", default="127.0.0.1",
                    help="address the Meshcat server listens on (default 127.0.0.1: this machine only)")
    pr.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_sensor_flags(pr)
    add_output_flags(pr)
    pr.set_defaults(func=cmd_run)

    from .bench import add_parser as add_bench
    from .envelope import add_parser as add_envelope
    from .sweep import add_parser as add_sweep

    add_sweep(sub)
    add_envelope(sub)
    add_bench(sub)
    for sp in sub.choices.values():  # defaults in every subcommand's help
        sp.formatter_class = HelpFormatter
    return p


def main(argv=None) -> int:
    """Entry point of the ``visadapt`` command: returns 0, 2 for bad input (one line on
    stderr, a :class:`visadapt.errors.VisadaptError`), 128 + signal when interrupted."""
    from .errors import Interrupted, VisadaptError
    from .interrupts import SignalGuard

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except VisadaptError as exc:  # a bad flag (OneLineParser): one line, exit 2
        print(f"visadapt: error: {exc}", file=sys.stderr)
        return 2
    with SignalGuard() as guard, one_line_warnings():
        args.guard = guard
        try:
            return int(args.func(args) or 0)
        except Interrupted as exc:
            print(f"visadapt: interrupted ({exc})", file=sys.stderr)
            return guard.exit_code
        except VisadaptError as exc:
            if args.debug:
                raise
            print(f"visadapt: error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("visadapt: interrupted", file=sys.stderr)
            return 130


def _json_default(obj):  # pragma: no cover - helper for commands writing JSON
    import numpy as np

    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(type(obj))


def write_json(path: str, payload) -> None:
    """Write ``payload`` as indented JSON (numpy arrays and scalars converted)."""
    with open(path, "w") as fh:
        json.dump(payload, fh, indent=2, default=_json_default)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
