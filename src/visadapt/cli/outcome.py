"""Exit codes of the ``visadapt`` command: the one mapping from run statuses to a code.

============  ==============================================================================
code          meaning
============  ==============================================================================
0             every law converged (``paper``, ``run``: each status ``ok``); ``sweep``,
              ``envelope``, ``compare``: every run ran (converged or not: that is their data);
              ``bench``: it ran
2             usage error or bad input (one line ``visadapt: error: ...``), nothing simulated
3             degraded: the worst law ran to the end but is ``degraded: ...`` (saturation,
              joint limits, features outside the image, rank loss, not converged)
4             aborted: the worst law left its bounds (``aborted: ...``; data kept up to then)
5             lost: ``sweep`` / ``envelope`` / ``compare`` lost a run to an error (an exception
              or a crashed worker: its row's status is ``error: ...``)
128 + signal  interrupted by SIGINT (130) or SIGTERM (143); partial results saved
============  ==============================================================================

Why these numbers: 1 stays Python's own code for an unexpected exception (a bug, with a
traceback), 2 is argparse's and the shell's usage error, 126-127 belong to the shell and
128 + N is the shell's convention for "killed by signal N", which scripts and CI runners
already read as an interruption. 3-5 are free in all of these. A command's code is the worst
of its laws': interrupted > lost > aborted > degraded > ok (the numeric maximum).
"""

from __future__ import annotations

import signal
from collections.abc import Iterable

OK = 0
USAGE = 2
DEGRADED = 3
ABORTED = 4
LOST = 5
SIGNAL_BASE = 128

#: The table of the module docstring, wrapped (the CLI's epilog; the README says the same).
EPILOG = """exit codes (the worst law decides):
  0    converged: every law 'ok' (sweep, envelope, compare: every run ran, converged or
       not; bench: it ran)
  2    usage error or bad input (one line 'visadapt: error: ...'), nothing simulated
  3    degraded: a law's status is 'degraded: ...'
  4    aborted: a law's status is 'aborted: ...' (data kept up to then)
  5    sweep, envelope, compare: a run lost to an error (status 'error: ...')
  130  interrupted by SIGINT (128 + signal; partial results saved)
  143  interrupted by SIGTERM (128 + signal; partial results saved)"""


def signal_code(name: str | None) -> int:
    """128 + the number of signal ``name`` ("SIGINT" -> 130, "SIGTERM" -> 143; None -> SIGINT)."""
    sig = getattr(signal, name or "SIGINT", None)
    return SIGNAL_BASE + int(sig if isinstance(sig, int) else signal.SIGINT)


def status_code(status: str) -> int:
    """The exit code of one status string ("ok", "degraded: ...", "aborted: ...",
    "interrupted: SIGTERM at t = ... s", "error: ..."); any other text counts as lost (5)."""
    head, _, rest = str(status).partition(":")
    head = head.strip()
    if head == "ok":
        return OK
    if head == "degraded":
        return DEGRADED
    if head == "aborted":
        return ABORTED
    if head == "interrupted":
        words = rest.split()
        return signal_code(words[0] if words and words[0].startswith("SIG") else None)
    return LOST


def exit_code(statuses: Iterable[str]) -> int:
    """The code of a ``paper`` / ``run`` command: the worst of its laws' statuses (0 if none)."""
    return max((status_code(s) for s in statuses), default=OK)


def lost(statuses: Iterable[str]) -> int:
    """How many of the statuses are runs lost to an error (``error: ...``)."""
    return sum(str(s).startswith("error") for s in statuses)


def batch_exit_code(statuses: Iterable[str], what: str = "runs") -> int:
    """The code of ``sweep`` / ``envelope`` / ``compare``: 5 if a run was lost to an error
    (one line on stderr says how many), else 0 (a run that did not converge is data)."""
    import sys

    statuses = list(statuses)
    n = lost(statuses)
    if not n:
        return OK
    print(f"visadapt: {n} of {len(statuses)} {what} lost to an error (status 'error: ...'); "
          f"exit code {LOST}", file=sys.stderr)
    return LOST
