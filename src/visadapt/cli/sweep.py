"""``visadapt sweep``: a robustness map over random starts (:mod:`visadapt.experiments.sweep`)."""

from __future__ import annotations

import os

from ..errors import InputError
from ..experiments.batched import MAX_BATCH_SIZE
from ..experiments.sweep import (
    MAX_SAMPLES,
    bin_edges,
    make_specs,
    plot_sweep,
    run_sweep,
    success_table,
    write_csv,
)
from ..sim.batch_plant import ENGINES
from .args import NONNEGATIVE, POSITIVE, SEED, WORKERS, number
from .interrupts import partial_note, run_map
from .outcome import batch_exit_code
from .run import load_robot_checked


def add_parser(sub) -> None:
    """Add the ``sweep`` subcommand to the ``visadapt`` subparsers ``sub`` (numeric flags
    checked at parse time: a non-finite or out-of-range value is a one-line error)."""
    p = sub.add_parser("sweep", help="robustness map over random starts (parallel / Dask)")
    p.add_argument("--robot", default=None, help="example-robot-data name or paper_3dof")
    p.add_argument("--urdf", default=None, help="URDF path (with --ee-frame)")
    p.add_argument("--ee-frame", default=None,
                   help="end-effector frame carrying the feature point (default: the arm's known "
                   "tool frame, else the last frame of the chain)")
    p.add_argument("--lock", nargs="*", default=None, metavar="JOINT",
                   help="joints to lock (default: the grippers of panda and z1, nothing otherwise)")
    p.add_argument("--controller", default="all",
                   choices=("inverse-jacobian", "transpose-jacobian", "kinematic", "all"),
                   help="which law(s) to sweep")
    p.add_argument("--mode", choices=("paper", "robust"), default="robust",
                   help="law mode: robust, or paper (the published laws)")
    p.add_argument("--samples", type=number(int, lo=1, hi=MAX_SAMPLES), default=20,
                   help="random starts per law, initial errors evenly spread on [0, max]")
    p.add_argument("--max-initial-error", type=NONNEGATIVE, default=100.0,
                   help="largest initial image error [px]")
    p.add_argument("--seed", type=SEED, default=0,
                   help="seed of the start directions and of the wrong initial estimates")
    p.add_argument("--duration", type=POSITIVE, default=20.0, help="simulated time per sample [s]")
    p.add_argument("--workers", type=WORKERS, default=None,
                   help="local processes (default: all cores)")
    add_batch_arguments(p, "samples")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="address of a running Dask scheduler, e.g. tcp://127.0.0.1:8786 "
                   "(default: local processes)")
    p.add_argument("--out", default=None,
                   help="output folder (default: out/sweep_<robot>_<mode>)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=cmd_sweep)


def add_batch_arguments(p, what: str) -> None:
    """``--batch N`` and ``--batch-engine`` of a map command whose items are ``what``."""
    p.add_argument("--batch", type=number(int, lo=1, hi=MAX_BATCH_SIZE), default=1, metavar="N",
                   help=f"simulate up to N {what} of one law together in each process (lock-step, "
                   "the same numbers; default 1: one at a time)")
    p.add_argument("--batch-engine", choices=ENGINES, default="exact",
                   help="rigid-body engine of a batch: exact (per-start ABA, bit-identical to "
                   "single runs) or pool (Pinocchio abaInParallel, equal to rounding)")


def default_out(robot: str, mode: str) -> str:
    """The sweep's default folder, ``out/sweep_<robot>_<mode>`` (a URDF path gives its file
    name without the extension)."""
    return os.path.join("out", f"sweep_{os.path.basename(robot).split('.')[0]}_{mode}")


def cmd_sweep(args) -> int:
    """``visadapt sweep``: run the samples, write sweep.csv and sweep.png, print the success
    table per initial-error bin. Returns the exit code: 0, or 5 when a sample was lost to an
    error (not when it merely did not converge; :mod:`visadapt.cli.outcome`)."""
    if bool(args.robot) == bool(args.urdf):
        raise InputError("give one of --robot NAME or --urdf PATH (with --ee-frame)")
    if args.urdf and not args.ee_frame:
        raise InputError("--urdf needs --ee-frame NAME")
    robot = args.robot or os.path.abspath(args.urdf)
    load_robot_checked(robot, ee_frame=args.ee_frame, lock=args.lock)  # fail fast on bad input
    ctrls = (["inverse-jacobian", "transpose-jacobian", "kinematic"] if args.controller == "all"
             else [args.controller])
    specs = make_specs(robot, ctrls, args.mode, args.samples, args.max_initial_error, args.seed,
                       args.duration, args.ee_frame, args.lock)
    out = args.out or default_out(robot, args.mode)
    os.makedirs(out, exist_ok=True)
    rows = run_map(args.guard, lambda stop: run_sweep(
        specs, args.workers, args.dask, progress=not args.quiet, batch=args.batch,
        engine=args.batch_engine, stop=stop))
    bins = bin_edges(args.max_initial_error)
    with args.guard.during("saving"):  # a signal during the sweep: its rows written, then exit
        write_csv(rows, os.path.join(out, "sweep.csv"))
        plot_sweep(rows, os.path.join(out, "sweep.png"), title=f"{os.path.basename(robot)} {args.mode}:",
                   bins=bins)
        partial_note(args.guard, len(rows), len(specs), "samples", os.path.join(out, "sweep.csv"))
    for r in success_table(rows, bins):
        print(f"{r['controller']:>20} {r['bin']:>12}  n = {r['n']:3d}  success {100 * r['success']:5.1f} %")
    print(f"wrote {os.path.join(out, 'sweep.csv')} and sweep.png")
    return batch_exit_code([r["status"] for r in rows], "samples")
