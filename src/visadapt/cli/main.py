"""Command line: ``visadapt paper | run | sweep | envelope | bench | compare | servo | warmup``
(``visadapt COMMAND --help``).

Bad input (a :class:`visadapt.errors.VisadaptError`) prints one line and exits with 2;
``--debug`` shows the traceback instead. The other exit codes (degraded, aborted, lost,
interrupted) are :mod:`visadapt.cli.outcome`'s.
"""

from __future__ import annotations

import argparse
import atexit
import json
import os
import sys
import threading

from .. import __version__
from ..errors import Interrupted, VisadaptError
from .args import (
    FINITE,
    POSITIVE,
    SEED,
    OneLineParser,
    add_output_flags,
    one_line_warnings,
    output_folder,
    precheck,
    save_options,
)
from .bench import add_parser as add_bench
from .common import (
    CONTROLLER_CHOICES,
    HelpFormatter,
    actuation,
    add_sensor_flags,
    controller_names,
    parse_floats,
    run_and_report,
    sensor_settings,
)
from .compare import add_parser as add_compare
from .envelope import add_parser as add_envelope
from .interrupts import SignalGuard
from .outcome import EPILOG as OUTCOME_EPILOG
from .outcome import USAGE, signal_code
from .run import add_plant_flags, cmd_run
from .servo import add_parser as add_servo
from .sweep import add_parser as add_sweep
from .warmup import add_parser as add_warmup

DESCRIPTION = ("visadapt: passivity-based adaptive visual servoing (H. Wang) for any URDF arm "
               "with a fixed, uncalibrated camera.")
EPILOG = ("commands: paper (reproduce the paper), run (any arm or a scenario file), sweep "
          "(robustness map), envelope (camera and drive limits a law survives), bench (timings), "
          "compare (the paper's laws against baselines), servo (a law on a real arm), warmup "
          "(compile the kernels once after installing). 'visadapt COMMAND --help' lists each "
          "command's options with their defaults.\n\n" + OUTCOME_EPILOG)


# -- commands ---------------------------------------------------------------------------------


def cmd_paper(args) -> int:
    """``visadapt paper``: the paper's 3-DOF case with its gains and estimates (Sec. IV);
    writes one folder per law into ``--out``. Returns the exit code: the worst law's
    (:mod:`visadapt.cli.outcome`: 0 ok, 3 degraded, 4 aborted)."""
    from ..experiments.scenarios.paper import paper_scenario

    q0 = None if args.q0 is None else parse_floats(args.q0, "--q0", 3)
    sc = paper_scenario(q0=q0, duration=args.duration, mode=args.mode, d_c_hat=args.d_c_hat)
    print(f"paper case: a_z = {list(sc.image.names_z)}, a_z_perp = {list(sc.image.names_perp)}, "
          f"a_d = {list(sc.dynamics.names)}; law mode {args.mode}, timing mode "
          f"{'continuous' if args.continuous else 'sampled (5 ms zero-order hold, RK4 1 ms)'}, "
          f"{args.duration:g} s")
    controllers = controller_names(args.controller)
    sc = actuation(sc, args)
    sensors = sensor_settings(args)
    precheck(sc, controllers, sensors=sensors)
    with output_folder(args, os.path.join("out", "paper")) as out:
        run_and_report(sc, controllers, out, "continuous" if args.continuous else "sampled",
                        not args.no_plots, progress=not args.quiet, sensors=sensors,
                        strict=args.strict, guard=args.guard, save_kw=save_options(args))
    return out.exit_code


def build_parser() -> argparse.ArgumentParser:
    """The ``visadapt`` argument parser with its subcommands (every flag documented,
    ``tests/test_cli_help.py``); bad flags are one typed line (:class:`.args.OneLineParser`)."""
    p = OneLineParser(prog="visadapt", description=DESCRIPTION, epilog=EPILOG,
                      formatter_class=HelpFormatter)
    p.add_argument("--version", action="version", version=f"visadapt {__version__}",
                   help="print the version and exit")
    p.add_argument("--debug", action="store_true", help="show tracebacks instead of one-line errors")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    _add_paper(sub)
    _add_run(sub)
    add_sweep(sub)
    add_envelope(sub)
    add_bench(sub)
    add_compare(sub)
    add_servo(sub)
    add_warmup(sub)
    for sp in sub.choices.values():  # defaults in every subcommand's help
        sp.formatter_class = HelpFormatter
    return p


def _add_paper(sub) -> None:
    """``visadapt paper``: the paper's simulation, with its flags."""
    pp = sub.add_parser("paper", help="reproduce the paper's simulation (Figs. 2-7)")
    pp.add_argument("--controller", choices=CONTROLLER_CHOICES, default="all",
                    help="which law(s) to run: one, or all three")
    pp.add_argument("--duration", type=POSITIVE, default=30.0, help="simulated time [s]")
    pp.add_argument("--continuous", action="store_true",
                    help="timing mode 'continuous': the controller at every RK4 stage "
                    "(default: timing mode 'sampled', 5 ms zero-order hold, RK4 1 ms)")
    pp.add_argument("--mode", choices=("paper", "robust"), default="paper",
                    help="law mode: paper = the published laws; robust = the measures of "
                    "docs/robust.md")
    pp.add_argument("--q0", default=None,
                    help="initial joint angles 'q1,q2,q3' [rad] (default: the paper's pi/3,pi/4,-pi/3)")
    pp.add_argument("--d-c-hat", type=FINITE, default=3.2, help="initial estimate of d_C [m]")
    pp.add_argument("--out", default=None, help="output folder (default: out/paper)")
    pp.add_argument("--no-plots", action="store_true", help="write no figures (summary.json and result.npz only)")
    pp.add_argument("--quiet", action="store_true", help="no progress bar")
    pp.add_argument("--strict", type=POSITIVE, default=None, metavar="SIGMA",
                    help="abort when sigma_min(J*^) < SIGMA [px m/rad] (strict rank mode)")
    add_sensor_flags(pp)
    add_output_flags(pp)
    pp.set_defaults(func=cmd_paper)


def _add_run(sub) -> None:
    """``visadapt run``: a scenario file, or any URDF arm with no tuning."""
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
    add_sensor_flags(pr)
    add_output_flags(pr)
    add_plant_flags(pr)
    pr.set_defaults(func=cmd_run)


def main(argv=None) -> int:
    """Entry point of the ``visadapt`` command: returns the exit code of
    :mod:`visadapt.cli.outcome` (0 converged, 2 bad input: one line on stderr, a
    :class:`visadapt.errors.VisadaptError`; 3 degraded, 4 aborted, 5 a run lost to an error,
    128 + signal when interrupted)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except VisadaptError as exc:  # a bad flag (OneLineParser): one line, exit 2
        print(f"visadapt: error: {exc}", file=sys.stderr)
        return USAGE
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
            return USAGE
        except KeyboardInterrupt:
            print("visadapt: interrupted", file=sys.stderr)
            return signal_code("SIGINT")


def command() -> None:
    """The installed ``visadapt`` command (and ``python -m visadapt.cli``): :func:`main` on
    ``sys.argv``, then the process ends with its exit code. With no other Python thread left
    it ends after the exit handlers (``atexit``) and flushing stdout and stderr, skipping the
    interpreter's teardown of every module (about 0.15 s once Numba's kernels are loaded:
    freeing their LLVM objects); the command's files are written and closed by then (atomic
    writes). With another thread alive it ends by ``sys.exit``, which joins it first."""
    code = main()
    if threading.active_count() > 1:
        sys.exit(code)
    atexit._run_exitfuncs()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):  # a closed or broken pipe: the interpreter's exit would fail too
        code = code or 1
    os._exit(code)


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
    command()
