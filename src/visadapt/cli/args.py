"""Checks and safety helpers of the command line (argument types, pre-run checks, output
options, warnings). Imported by :mod:`visadapt.cli.main`; light (no numpy at import)."""

from __future__ import annotations

import argparse
import os
import sys

from ..errors import InputError, OutputError
from ..experiments.limits import check_run_size
from ..laws import CONTROLLERS
from ..sim.sensors import CameraSensor
from .outputs import OutputFolder, check_path


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a bad flag is an :class:`InputError` (the CLI prints one line and exits
    with 2, like every other bad input) instead of usage text and SystemExit."""

    def error(self, message):
        """Raise the parser's complaint as one typed :class:`~visadapt.errors.InputError` line
        (cut to a readable length) instead of printing the usage and exiting."""
        command = self.prog.partition(" ")[2]
        if len(message) > 500:  # argparse echoes the flags it rejects, however long
            message = f"{message[:480]}... ({len(message)} characters)"
        raise InputError(f"{command}: {message}" if command else message)


def nothing():
    """A context manager that does nothing (a stand-in for an optional guard)."""
    import contextlib

    return contextlib.nullcontext()


def output_folder(args, default: str):
    """The checked, locked output folder (entered by the caller before any simulation); a
    rerun of the same command replaces the previous run once complete (:mod:`visadapt.cli.outputs`)."""
    return OutputFolder(args.out or default, overwrite=args.overwrite,
                        command=getattr(args, "command", None))


def save_options(args) -> dict:
    """Keyword arguments of :meth:`SimulationResult.save` from ``--full-precision`` and
    ``--decimate``."""
    return {"compact": not args.full_precision, "decimate": args.decimate}


def precheck(scenario, controllers, duration=None, sensors=None) -> None:
    """Everything that can be refused before a simulation starts: run size (``duration`` [s],
    default the scenario's), inertia of the torque laws, camera timing against the control
    period."""
    check_run_size(scenario, duration)
    if sensors is not None:
        CameraSensor(sensors, scenario.control_period)
    if any(CONTROLLERS[k].uses_dynamics for k in controllers):
        scenario.robot.require_inertia()


def add_output_flags(p) -> None:
    """Add the output flags (``--overwrite``, ``--full-precision``, ``--decimate``) to the
    subcommand parser ``p``."""
    g = p.add_argument_group("outputs")
    g.add_argument("--overwrite", action="store_true",
                   help="also replace a previous visadapt run of another command (or without "
                        "run.json) in --out; a rerun of the same command replaces its previous "
                        "run without it, once the new run is complete; files visadapt did not "
                        "write are never removed")
    g.add_argument("--full-precision", action="store_true",
                   help="result.npz with exact float64 arrays (default: compact float32)")
    g.add_argument("--decimate", type=number(int, lo=1, hi=1_000_000), default=1, metavar="K",
                   help="keep every K-th row in result.npz (the summary uses every row)")


def number(kind, lo=None, hi=None, lo_open=False):
    """argparse type: a finite ``kind`` number within [lo, hi] (``lo_open``: > lo)."""
    import math

    def parse(text):
        try:
            v = kind(text)
        except (TypeError, ValueError, OverflowError):
            raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}"
                                             f", got {text[:60]!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text[:60]!r}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise argparse.ArgumentTypeError(f"must be {'>' if lo_open else '>='} {lo}, got {v}")
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"must be <= {hi:g}, got {v}")
        return v

    bounds = (f" {'>' if lo_open else '>='} {lo}" if lo is not None else "") + (
        f" and <= {hi:g}" if hi is not None else "")
    parse.__doc__ = f"argparse type: a finite {kind.__name__}{bounds} (else a typed one-line error)."
    return parse


SEED = number(int, lo=0, hi=2**63 - 1)
POSITIVE = number(float, lo=0.0, lo_open=True)
NONNEGATIVE = number(float, lo=0.0)
FINITE = number(float)
WORKERS = number(int, lo=1, hi=4096)


def check_html(path):
    """The --html path, absolute, checked before any simulation (a file in a writable folder)."""
    if path is None:
        return None
    path = os.path.abspath(check_path(path, "--html"))
    folder = os.path.dirname(path)
    if os.path.isdir(path):
        raise OutputError(path, "--html must be a file path, not a folder")
    if not os.path.isdir(folder) or not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(folder, "--html: the folder does not exist or is not writable")
    return path


def one_line_warnings():
    """Warnings printed as 'visadapt: warning: ...' (no source line)."""
    import contextlib
    import warnings

    @contextlib.contextmanager
    def ctx():
        old = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            print(f"visadapt: warning: {message}", file=sys.stderr)

        warnings.showwarning = show
        try:
            yield
        finally:
            warnings.showwarning = old

    return ctx()
