"""``visadapt envelope``: camera rate x latency x noise map of a law
(:mod:`visadapt.experiments.envelope`)."""

from __future__ import annotations

import os

import numpy as np

from ..errors import InputError
from ..experiments.envelope import LAWS, TOGGLES, grid, plot_envelope, run_envelope, summarise, write_csv
from ..experiments.scenarios.points import feature_points
from .args import FINITE, SEED, WORKERS
from .interrupts import partial_note, run_map
from .outcome import batch_exit_code
from .run import load_robot_checked
from .sweep import add_batch_arguments


def add_parser(sub) -> None:
    """Add the ``envelope`` subcommand to the ``visadapt`` subparsers ``sub``."""
    p = sub.add_parser("envelope", help="camera rate x latency x noise (+ dropouts, torque "
                       "limits) map of a law (parallel / Dask)")
    p.add_argument("--robot", required=True, help="example-robot-data name or paper_3dof")
    p.add_argument("--features", default="", metavar="N|x,y,z;...",
                   help="feature points as for 'visadapt run --features' (default: the arm's)")
    p.add_argument("--controller", default="all", choices=(*LAWS, "all"), help="which law(s)")
    p.add_argument("--mode", choices=("paper", "robust"), default="robust",
                   help="law mode: robust, or paper (the published laws)")
    p.add_argument("--quick", action="store_true",
                   help="15/30/60 Hz x 0, 2 frames x 0, 1 px and three extra rows")
    p.add_argument("--duration", type=FINITE, default=20.0, help="simulated time per cell [s]")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the noise and the estimates")
    p.add_argument("--without", nargs="*", default=(), metavar="MEASURE",
                   help=f"robust measures to switch off (before/after maps): {', '.join(TOGGLES)}")
    p.add_argument("--workers", type=WORKERS, default=None, help="local processes (default: all cores)")
    add_batch_arguments(p, "cells")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="address of a running Dask scheduler (default: local processes)")
    p.add_argument("--out", default=None, help="output folder (default: out/envelope_<robot>_<mode>)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=cmd_envelope)


def cmd_envelope(args) -> int:
    """``visadapt envelope``: run the cells, write envelope.csv and envelope.png, print the
    success per law. Returns the exit code: 0, or 5 when a cell was lost to an error (not
    when a law failed in it: that is the map; :mod:`visadapt.cli.outcome`)."""
    if not (args.duration >= 10.0 and np.isfinite(args.duration)):
        raise InputError(f"--duration must be >= 10 s (success is judged on the last 5 s), got "
                         f"{args.duration}")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    load_robot_checked(args.robot)  # fail fast on a bad name
    bad = [m for m in args.without if m not in TOGGLES]
    if bad:
        raise InputError(f"--without: unknown measure {bad[0]!r}; valid: {', '.join(TOGGLES)}")
    laws = list(LAWS) if args.controller == "all" else [args.controller]
    if args.features:
        feature_points(args.features)  # a bad --features is a one-line error before any run
    cells = grid(args.robot, laws, args.mode, args.quick, args.duration, args.seed, args.without,
                 args.features)
    tag = "".join(f"_without_{m}" for m in args.without)
    if args.features:
        tag += f"_{len(feature_points(args.features))}pt"
    out = args.out or os.path.join("out", f"envelope_{args.robot}_{args.mode}{tag}")
    os.makedirs(out, exist_ok=True)
    rows = run_map(args.guard, lambda stop: run_envelope(
        cells, args.workers, args.dask, progress=not args.quiet, batch=args.batch,
        engine=args.batch_engine, stop=stop))
    with args.guard.during("saving"):  # a signal during the map: its rows written, then exit
        write_csv(rows, os.path.join(out, "envelope.csv"))
        plot_envelope(rows, os.path.join(out, "envelope.png"),
                      title=f"{args.robot}{tag}, {args.mode} mode, {args.duration:g} s runs, difference "
                      "velocity; success = no abort and RMS last 5 s per point <= max(1 px, 3 sigma)")
        partial_note(args.guard, len(rows), len(cells), "cells", os.path.join(out, "envelope.csv"))
    for s in summarise(rows):
        (g_ok, g_n), (t_ok, t_n) = s["grid"], s["typical"]
        extra = ", ".join(f"{k}: {'ok' if r['success'] else 'FAIL'} "
                          f"({r['rms_per_point_px']:.3g} px)" for k, r in s["extra"].items())
        peak = "-" if s["peak_over_limit"] is None else f"{s['peak_over_limit']:.2f}"
        refused = ("" if s["refused_over_limit"] is None
                   else f" (torque stop refused up to {s['refused_over_limit']:.2f})")
        print(f"{s['controller']:>19}: grid {g_ok}/{g_n} ({100 * g_ok / max(g_n, 1):.0f} %), "
              f"30 Hz/1-2 fr/<=1 px {t_ok}/{t_n}; {extra}; peak |tau|/limit {peak}{refused}")
    print(f"wrote {os.path.join(out, 'envelope.csv')} and envelope.png")
    return batch_exit_code([r["status"] for r in rows], "cells")
