"""``visadapt bench``: time the controller step and the simulations
(:mod:`visadapt.experiments.bench`)."""

from __future__ import annotations

import json
import os
import sys

from ..errors import InputError


def add_parser(subparsers) -> None:
    """Add the ``bench`` subcommand (``--quick``, ``--json FILE``)."""
    p = subparsers.add_parser("bench", help="time the controller step and the simulations")
    p.add_argument("--quick", action="store_true", help="short run (about half a minute)")
    p.add_argument("--json", metavar="FILE", default=None,
                   help="write the tables as JSON to FILE (its folder must exist)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_bench)


def cmd_bench(args) -> int:
    """``visadapt bench``: run the bench, print the tables (and write them as JSON); exit 0."""
    from ..experiments.bench.run import run_bench
    from ..experiments.bench.tables import format_tables

    def say(msg):
        sys.stderr.write(msg + "\n")
        sys.stderr.flush()

    if args.json:  # fail before the bench, and create no folder the user did not ask for
        folder = os.path.dirname(os.path.abspath(args.json))
        if not os.path.isdir(folder):
            raise InputError(f"--json: folder '{folder}' does not exist (create it first)")
    result = run_bench(quick=args.quick, progress=None if args.quiet else say)
    print(format_tables(result))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=2)
            fh.write("\n")
        print(f"written {os.path.abspath(args.json)}")
    return 0


def main(argv=None) -> int:
    """``python -m visadapt.cli.bench [--quick] [--json FILE]``."""
    import argparse

    parser = argparse.ArgumentParser(prog="visadapt bench", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command")
    add_parser(sub)
    args = parser.parse_args(["bench", *(sys.argv[1:] if argv is None else argv)])
    return int(args.func(args) or 0)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
