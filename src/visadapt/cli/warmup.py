"""``visadapt warmup``: compile the laws' kernels into the cache before any loop runs
(:mod:`visadapt.servo.warmup`; ``scripts/install.sh`` runs it)."""

from __future__ import annotations

import time


def add_parser(subparsers) -> None:
    """Add the ``warmup`` subcommand (``--quiet``)."""
    p = subparsers.add_parser("warmup", help="compile the laws' kernels into the cache (once, "
                              "after installing), so that no control loop compiles")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=cmd_warmup)


def cmd_warmup(args) -> int:
    """Build every kernel the three laws use (both modes); print what it took; exit 0."""
    from .._numerics.jit import numba_available
    from ..servo.warmup import warmup

    if not numba_available():
        if not args.quiet:
            print("warmup: Numba is not installed (the 'fast' extra): nothing to compile; the "
                  "laws run on numpy")
        return 0
    t0 = time.perf_counter()
    rows = warmup()
    if not args.quiet:
        n = sum(r["compiled"] for r in rows)
        print(f"warmup: {len(rows)} law builds, {n} of them compiled, in "
              f"{time.perf_counter() - t0:.1f} s; the kernels are cached")
    return 0
