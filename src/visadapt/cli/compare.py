"""``visadapt compare``: every method on the same scenario, a table, a CSV and figures.

    visadapt compare --paper [--d-c-hat -4] [--methods a,b,...] [--samples N] [--out DIR]
    visadapt compare --robot panda [--features 4] [--z-hat0 -1.3] [--mode paper|robust] ...
    visadapt compare --urdf PATH --ee-frame NAME ...
"""

from __future__ import annotations

import os
import platform
import sys

from ..errors import InputError, Interrupted
from .args import FINITE, NONNEGATIVE, POSITIVE, SEED, WORKERS, number
from .common import add_sensor_flags, sensor_settings
from .interrupts import partial_note, run_map
from .outcome import batch_exit_code


def add_parser(sub) -> None:
    """Register ``visadapt compare`` on the CLI's subparsers."""
    from ..experiments.sweep import MAX_SAMPLES

    p = sub.add_parser("compare", help="the paper's laws against the baselines, same scenario")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--paper", action="store_true", help="the paper's 3-DOF case")
    src.add_argument("--robot", help="example-robot-data name (panda, ur5, ...)")
    src.add_argument("--urdf", help="URDF path (with --ee-frame)")
    p.add_argument("--ee-frame", default=None,
                   help="end-effector frame carrying the feature points (with --urdf)")
    p.add_argument("--lock", nargs="*", default=None, metavar="JOINT",
                   help="joints to lock at their neutral position")
    p.add_argument("--features", default=None,
                   help="N points, or offsets 'x,y,z;x,y,z' in the EE frame [m] (as visadapt run)")
    p.add_argument("--methods", default=None, help="comma-separated names, or 'all' "
                   "(default: the paper's laws and one of each baseline)")
    p.add_argument("--mode", choices=("paper", "robust"), default=None,
                   help="law mode of the scenario (default: paper for --paper, robust for arms)")
    p.add_argument("--duration", type=POSITIVE, default=None, help="[s] (30 paper, 20 arms)")
    p.add_argument("--d-c-hat", type=FINITE, default=None, help="paper arm: initial d_C^ [m]")
    p.add_argument("--z-hat0", type=FINITE, default=None,
                   help="initial estimated depth of point 1 [m] (shifts the constant depth term)")
    p.add_argument("--trajectory", choices=("circle", "pose"), default="circle",
                   help="circle (default) or pose: a realizable rigid motion (several points)")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the wrong initial estimates")
    p.add_argument("--samples", type=number(int, lo=0, hi=MAX_SAMPLES), default=0,
                   help="seeded random starts (0: none)")
    p.add_argument("--max-initial-error", type=NONNEGATIVE, default=60.0, help="[px] of the samples")
    p.add_argument("--workers", type=WORKERS, default=None, help="local processes (all cores)")
    p.add_argument("--dask", default=None, help="address of a Dask scheduler")
    p.add_argument("--continuous", action="store_true", help="controller at every RK4 stage")
    p.add_argument("--out", default=None, help="output folder (default out/compare_<robot>)")
    p.add_argument("--no-plots", action="store_true", help="write no figures (tables only)")
    add_sensor_flags(p)
    p.set_defaults(func=cmd_compare)


def cmd_compare(args) -> int:
    """``visadapt compare``: run the methods on one scenario and write the tables and figures;
    returns the exit code: 0, or 5 when a run was lost to an error (not when a method merely
    did not converge: that is the comparison; :mod:`visadapt.cli.outcome`)."""
    from ..experiments.compare import harness, report
    from ..experiments.compare.methods import DEFAULT_METHODS, METHODS, method, settings
    from ..experiments.scenarios.points import feature_points

    if args.urdf and not args.ee_frame:
        raise InputError("--urdf needs --ee-frame NAME")
    if args.paper and args.features:
        raise InputError("--features is for --robot/--urdf (the paper arm has one point)")
    if args.samples and args.trajectory == "pose":
        raise InputError("--samples draws circle targets (as visadapt sweep); not with --trajectory pose")
    if args.d_c_hat is not None and not args.paper:
        raise InputError("--d-c-hat is for --paper; use --z-hat0 on other arms")
    names = (list(DEFAULT_METHODS) if not args.methods else
             list(METHODS) if args.methods == "all" else
             [n.strip() for n in args.methods.split(",") if n.strip()])
    for n in names:
        method(n)  # fail fast, listing the valid names
    robot = "paper_3dof" if args.paper else (args.robot or os.path.abspath(args.urdf))
    feats = None if not args.features else tuple(map(tuple, feature_points(args.features)))
    spec = harness.CaseSpec(robot=robot, mode=args.mode or ("paper" if args.paper else "robust"),
                    duration=args.duration or (30.0 if args.paper else 20.0), seed=args.seed,
                    d_c_hat=args.d_c_hat, z_hat0=args.z_hat0, features=feats,
                    ee_frame=args.ee_frame, lock=tuple(args.lock) if args.lock else None,
                    trajectory=args.trajectory)
    timing = "continuous" if args.continuous else "sampled"
    sensors = sensor_settings(args)
    sc = harness.nominal_scenario(spec)
    tag = os.path.basename(robot).split(".")[0]
    out = args.out or os.path.join("out", f"compare_{tag}")
    os.makedirs(out, exist_ok=True)
    print(f"{sc.name}: n = {sc.robot.nv}, {sc.robot.n_features} point(s), mode {sc.mode}, "
          f"{sc.duration:g} s, control {1e3 * sc.control_period:g} ms; {len(names)} methods",
          file=sys.stderr)
    nominal, results = [], {}
    for n in names:
        try:
            row, res, _ = harness.run_method(sc, n, timing, sensors=sensors)
            results[n] = res
        except (InputError, Interrupted):
            raise
        except Exception as exc:  # noqa: BLE001 -- a method that raises is a lost row
            row = harness.failed(spec, n, exc)
        row.update(sample=-1, seed=spec.seed)
        nominal.append(row)
        print(f"  {n:34s} RMS5 {row['rms_error_last_5s_px']!s:.8} px  {row['status'][:50]}",
              file=sys.stderr)
    samples = []
    if args.samples:
        specs = harness.sample_specs(spec, args.samples, args.max_initial_error, args.seed)
        samples = run_map(args.guard, lambda stop: harness.run_samples(
            specs, names, args.workers, args.dask, timing, sensors, stop=stop))
    with args.guard.during("saving"):  # a signal during the starts: the rows done, then its exit
        report.write_csv(nominal + samples, os.path.join(out, "compare.csv"))
        partial_note(args.guard, len(samples), args.samples * len(names), "runs",
                     os.path.join(out, "compare.csv"))
    text = report.table(nominal, samples)
    with open(os.path.join(out, "table.md"), "w") as fh:
        fh.write(text + "\n")
    st = settings(sc, names)
    st.update(timing=timing, samples=args.samples, max_initial_error_px=args.max_initial_error,
              d_c_hat=args.d_c_hat, z_hat0=args.z_hat0, trajectory=args.trajectory,
              sensors=None if sensors is None else sensors.__dict__,
              gamma_d_bounded_per_joint=bool(args.trajectory == "pose" and sc.mode == "robust"
                                             and 2 * sc.robot.n_features > sc.robot.nv),
              machine=f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
              command=" ".join(["visadapt"] + sys.argv[1:]))
    report.write_settings(st, os.path.join(out, "settings.json"))
    if not args.no_plots:
        report.figures(results, out)
    print(text)
    print(f"outputs: {os.path.abspath(out)}", file=sys.stderr)

    return batch_exit_code([r["status"] for r in nominal + samples], "runs")
