"""Command line: ``visadapt paper | run | sweep | bench``.

Bad input (a :class:`visadapt.errors.VisadaptError`) prints one line and exits with 2;
``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

CONTROLLER_CHOICES = ("inverse-jacobian", "transpose-jacobian", "kinematic", "all")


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
    """Fixed-width table of summary.json rows."""
    head = ("controller", "|Δx(0)| px", "final px", "RMS last 5 s", "max px", "max|τ| N m",
            "min σ(Ĵ*)", "wall s", "status")
    lines = ["  ".join(f"{h:>12}" for h in head)]
    def f(v, fmt):
        return "-" if v is None or (isinstance(v, float) and v != v) else format(v, fmt)

    for s in rows:
        tau = s.get("max_abs_torque")
        tau_s = "-" if not tau or any(v is None for v in tau) else f"{max(tau):.1f}"
        vals = (s["controller"], f(s["initial_error_px"], ".2f"), f(s["final_error_px"], ".3f"),
                f(s["rms_error_last_5s_px"], ".3f"), f(s["max_error_px"], ".2f"), tau_s,
                f(s["min_sigma_Jstar_hat"], ".1f"), f(s["wall_time_s"], ".2f"), s["status"])
        lines.append("  ".join(f"{v:>12}" for v in vals))
    return "\n".join(lines)


def _sensors(args):
    """SensorModel from the --noise-px/--quantize/--camera-hz/--latency-frames/--velocity flags."""
    if not (args.noise_px or args.quantize or args.camera_hz or args.latency_frames
            or args.velocity != "model"):
        return None
    from .simulation import SensorModel

    return SensorModel(noise_px=args.noise_px, quantize=args.quantize,
                       frame_period=None if not args.camera_hz else 1.0 / args.camera_hz,
                       latency_frames=args.latency_frames, velocity=args.velocity,
                       seed=args.sensor_seed)


def _add_sensor_flags(p) -> None:
    g = p.add_argument_group("camera realism (sampled timing only)")
    g.add_argument("--noise-px", type=float, default=0.0, help="pixel noise sigma [px]")
    g.add_argument("--quantize", action="store_true", help="round pixels to integers")
    g.add_argument("--camera-hz", type=float, default=None, help="camera frame rate [Hz]")
    g.add_argument("--latency-frames", type=int, default=0, help="camera latency [frames]")
    g.add_argument("--velocity", choices=("model", "difference"), default="model",
                   help="image velocity: true model, or filtered difference of measurements")
    g.add_argument("--sensor-seed", type=int, default=0)


def _run_and_report(scenario, controllers, out, timing, plots, progress, title_prefix="",
                    sensors=None, strict=None):
    from .scenarios.base import run, true_values

    results, rows = {}, []
    ctrl_kw = {} if strict is None else {"strict": True, "rank_threshold": strict}
    for kind in controllers:
        res = run(scenario, kind, timing=timing, progress=progress, sensors=sensors,
                  controller_options=ctrl_kw)
        folder = os.path.join(out, kind)
        res.save(folder)
        summary = res.summary()
        rows.append(summary)
        results[kind] = res
        if plots:
            from .plots import controller_figures

            controller_figures(res, folder, true_values(scenario), title=f"{title_prefix}{kind}:")
    if plots and len(results) > 1:
        from .plots import comparison_figure

        comparison_figure(results, os.path.join(out, "comparison.png"))
    print(summary_table(rows))
    print(f"results in {os.path.abspath(out)}/<controller>/(summary.json, result.npz"
          + (", *.png)" if plots else ")"))
    return results


def _add_plant_flags(p) -> None:
    g = p.add_argument_group("plant and vision in the loop (visadapt.servo, visadapt.vision)")
    g.add_argument("--plant", choices=("pinocchio", "mujoco"), default="pinocchio",
                   help="the simulated arm: visadapt's Pinocchio plant (default) or the MuJoCo "
                        "twin of the same URDF (extra 'mujoco')")
    g.add_argument("--vision", choices=("aruco",), default=None,
                   help="measure through a rendered ArUco marker on the end effector, detected "
                        "by OpenCV (extra 'vision'); uses --camera-hz (default 30) and "
                        "--latency-frames")
    g.add_argument("--image-noise", type=float, default=0.0,
                   help="Gaussian noise on the rendered frames [grey levels of 255]")
    g.add_argument("--marker-side", type=float, default=0.08, help="marker side [m]")
    g.add_argument("--hide-frames", type=float, default=0.0, metavar="FRACTION",
                   help="fraction of camera frames with the marker hidden (lost frames)")


def _run_plant_or_vision(args, sc, controllers, out, timing):
    """``visadapt run --plant/--vision``: each law through :func:`visadapt.servo.runs.run_scenario`."""
    from .errors import InputError
    from .servo.runs import run_scenario

    if timing != "sampled":
        raise InputError("--plant mujoco and --vision run the sampled controller (drop --continuous)")
    if _sensors(args) is not None and not args.vision:
        raise InputError("camera realism flags with --plant mujoco need --vision (or the Pinocchio plant)")
    if args.vision and (args.noise_px or args.quantize or args.velocity != "model"):
        raise InputError("with --vision the measurement is the detector's: use --image-noise, "
                         "not --noise-px/--quantize/--velocity")
    results, rows = {}, []
    for kind in controllers:
        res = run_scenario(sc, kind, plant=args.plant, vision=args.vision,
                           camera_hz=args.camera_hz or 30.0, latency_frames=args.latency_frames,
                           noise_px=args.image_noise, marker_side=args.marker_side,
                           drop=args.hide_frames,
                           seed=args.sensor_seed, progress=not args.quiet)
        res.save(os.path.join(out, kind))
        rows.append(res.summary())
        results[kind] = res
        acc = res.metadata.get("vision")
        if acc and acc.get("centre_error_px"):
            c, k = acc["centre_error_px"], acc["corner_error_px"]
            print(f"{kind}: detector on {acc['frames']} frames ({acc['lost']} lost): corners "
                  f"{k['mean']:.3f} / {k['p95']:.3f} / {k['max']:.3f} px, centre {c['mean']:.3f} / "
                  f"{c['p95']:.3f} / {c['max']:.3f} px (mean / p95 / max), render "
                  f"{acc['render_ms']:.2f} ms, detect {acc['detect_ms']:.2f} ms")
    print(summary_table(rows))
    print(f"results in {os.path.abspath(out)}/<controller>/(summary.json, result.npz)")
    return results


# -- commands ---------------------------------------------------------------------------------


def cmd_paper(args) -> int:
    from .scenarios.paper import paper_scenario

    q0 = None if args.q0 is None else _floats(args.q0, "--q0", 3)
    sc = paper_scenario(q0=q0, duration=args.duration, mode=args.mode, d_c_hat=args.d_c_hat)
    print(f"paper case: a_z = {list(sc.image.names_z)}, a_z_perp = {list(sc.image.names_perp)}, "
          f"a_d = {list(sc.dynamics.names)}; mode {args.mode}, "
          f"{'continuous' if args.continuous else 'sampled 5 ms / RK4 1 ms'}, {args.duration:g} s")
    _run_and_report(sc, _controllers(args.controller), args.out,
                    "continuous" if args.continuous else "sampled", not args.no_plots,
                    progress=not args.quiet, sensors=_sensors(args), strict=args.strict)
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
    from .errors import InputError
    from .robot import load_robot
    from .scenarios.config import load_scenario_file
    from .scenarios.generic import arm_scenario

    if args.scenario:
        if args.robot or args.urdf:
            raise InputError("give --scenario or --robot/--urdf, not both")
        sc, opts = load_scenario_file(args.scenario)
        if args.duration is not None or args.mode is not None:
            sc = sc.with_(duration=args.duration or sc.duration, mode=args.mode or sc.mode)
    else:
        if bool(args.robot) == bool(args.urdf):
            raise InputError("give one of --robot NAME, --urdf PATH or --scenario FILE.toml")
        if args.urdf and not args.ee_frame:
            raise InputError("--urdf needs --ee-frame NAME (the frame carrying the feature points)")
        features = _features(args.features) if args.features else [[0.0, 0.0, 0.1]]
        robot = load_robot(args.robot or args.urdf, ee_frame=args.ee_frame,
                           lock=args.lock, features=features)
        sc = arm_scenario(robot, duration=args.duration or 20.0, mode=args.mode or "robust",
                          seed=args.seed)
        opts = {"controllers": None, "timing": "sampled", "out": None}
    controllers = _controllers(args.controller) if args.controller else (opts["controllers"] or
                                                                         _controllers("all"))
    out = args.out or opts["out"] or os.path.join("out", sc.name)
    timing = "continuous" if args.continuous else opts["timing"]
    print(f"{sc.name}: n = {sc.robot.nv} DOF, {sc.robot.n_features} feature point(s), "
          f"m1 = {sc.image.m1}, m2 = {sc.image.m2}, p = {sc.dynamics.p}; mode {sc.mode}, "
          f"{sc.duration:g} s, control {1e3 * sc.control_period:g} ms")
    if args.plant != "pinocchio" or args.vision:
        results = _run_plant_or_vision(args, sc, controllers, out, timing)
    else:
        results = _run_and_report(sc, controllers, out, timing, not args.no_plots,
                                  progress=not args.quiet, sensors=_sensors(args))
    if args.html or args.meshcat:
        from . import viz

        res = results[controllers[0]]
        if args.html:
            viz.record_html(sc.robot, sc.camera, res.t, res.q, res.x, res.x_d, args.html,
                            camera_estimated=sc.camera_estimated)
            print(f"animation: {os.path.abspath(args.html)}")
        if args.meshcat:
            viz.show_live(sc.robot, sc.camera, res.t, res.q, res.x, res.x_d,
                          camera_estimated=sc.camera_estimated)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="visadapt", description=__doc__.splitlines()[0])
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", required=True)

    pp = sub.add_parser("paper", help="reproduce the paper's simulation (Figs. 2-7)")
    pp.add_argument("--controller", choices=CONTROLLER_CHOICES, default="all")
    pp.add_argument("--duration", type=float, default=30.0, help="simulated time [s]")
    pp.add_argument("--continuous", action="store_true",
                    help="evaluate the controller at every RK4 stage (default: 5 ms ZOH)")
    pp.add_argument("--mode", choices=("paper", "robust"), default="paper",
                    help="paper: the published laws (default); robust: rank guard etc.")
    pp.add_argument("--q0", default=None, help="initial joint angles 'q1,q2,q3' [rad]")
    pp.add_argument("--d-c-hat", type=float, default=3.2, help="initial estimate of d_C [m]")
    pp.add_argument("--out", default=os.path.join("out", "paper"), help="output folder")
    pp.add_argument("--no-plots", action="store_true")
    pp.add_argument("--quiet", action="store_true", help="no progress bar")
    pp.add_argument("--strict", type=float, default=None, metavar="SIGMA",
                    help="abort when sigma_min(J*^) < SIGMA [px m/rad] (strict rank mode)")
    _add_sensor_flags(pp)
    pp.set_defaults(func=cmd_paper)

    pr = sub.add_parser("run", help="run a scenario file, or any URDF arm with no tuning")
    pr.add_argument("--scenario", help="scenario file (TOML), see visadapt.scenarios.config")
    pr.add_argument("--robot", help="example-robot-data name (panda, ur5, ...) or paper_3dof")
    pr.add_argument("--urdf", help="path to a URDF (with --ee-frame)")
    pr.add_argument("--ee-frame", help="end-effector frame carrying the feature points")
    pr.add_argument("--lock", nargs="*", default=None, help="joints to lock (e.g. fingers)")
    pr.add_argument("--features", help="N points, or offsets 'x,y,z;x,y,z' in the EE frame [m]")
    pr.add_argument("--controller", choices=CONTROLLER_CHOICES, default=None)
    pr.add_argument("--duration", type=float, default=None, help="simulated time [s] (20)")
    pr.add_argument("--mode", choices=("paper", "robust"), default=None,
                    help="robust (default for a user's arm) or paper (published laws)")
    pr.add_argument("--seed", type=int, default=0, help="seed of the wrong initial estimates")
    pr.add_argument("--continuous", action="store_true", help="controller at every RK4 stage")
    pr.add_argument("--out", default=None, help="output folder (default out/<robot>)")
    pr.add_argument("--no-plots", action="store_true")
    pr.add_argument("--html", default=None, help="record a self-contained Meshcat animation")
    pr.add_argument("--meshcat", action="store_true", help="show the run live in Meshcat")
    pr.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_sensor_flags(pr)
    _add_plant_flags(pr)
    pr.set_defaults(func=cmd_run)

    from .bench import add_parser as add_bench
    from .sweep import add_parser as add_sweep

    add_sweep(sub)
    add_bench(sub)
    return p


def main(argv=None) -> int:
    from .errors import VisadaptError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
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
    with open(path, "w") as fh:
        json.dump(payload, fh, indent=2, default=_json_default)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
