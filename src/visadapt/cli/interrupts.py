"""SIGINT / SIGTERM that keep the data: stop the law in progress cleanly, save, exit non-zero.

:class:`SignalGuard` installs handlers for SIGINT and SIGTERM (main thread only) and knows
what the program is doing:

* ``simulating``: the signal is noted; the controller, wrapped by :meth:`SignalGuard.wrap`,
  raises :class:`~visadapt.errors.Interrupted` at its next step (within one control period).
  The simulator turns that fault into a normal stop that returns every row recorded so far,
  and :meth:`SignalGuard.mark` relabels the result ``interrupted: SIGTERM at t = ... s``. A
  second signal while simulating raises at once;
* ``mapping`` (a sweep, map or comparison, :func:`run_map`): the first signal is noted, the
  map starts no new run and ends with the runs done (they are written, then the command exits
  with the signal's code); a second signal raises at once, with the rows done so far;
* ``saving``: the signal is noted and acted on after the files are complete (:meth:`check`);
* otherwise SIGTERM raises :class:`~visadapt.errors.Interrupted` and SIGINT
  ``KeyboardInterrupt`` right away (``finally`` blocks, e.g. the one stopping a Meshcat
  server, still run; Ctrl-C still closes the live viewer normally).

The exit status after an interruption is ``128 + signal number`` (130 for SIGINT, 143 for
SIGTERM; :func:`visadapt.cli.outcome.signal_code`, the CLI's one table of exit codes).
"""

from __future__ import annotations

import contextlib
import signal
import threading

from ..errors import Interrupted
from .outcome import signal_code

SIGNALS = ("SIGINT", "SIGTERM")


class SignalGuard:
    """SIGINT and SIGTERM handling of the CLI: a signal during a simulation stops it at the
    next control step (the partial result is saved as ``interrupted``); during a save it is
    deferred until the files are complete."""

    def __init__(self):
        self.received: str | None = None
        self.phase = "idle"
        self._old = {}

    def __enter__(self) -> SignalGuard:
        if threading.current_thread() is threading.main_thread():
            for name in SIGNALS:
                sig = getattr(signal, name)
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()

    def _handler(self, signum, _frame) -> None:
        name = signal.Signals(signum).name
        again = self.received is not None
        self.received = self.received or name
        if self.phase == "saving" or (self.phase in ("simulating", "mapping") and not again):
            return
        if name == "SIGINT":  # Python's own behaviour (e.g. Ctrl-C closes the Meshcat viewer)
            raise KeyboardInterrupt
        raise Interrupted(name)

    @property
    def exit_code(self) -> int:
        """128 + the signal number received (the shell's convention, :mod:`visadapt.cli.outcome`)."""
        return signal_code(self.received)

    @contextlib.contextmanager
    def during(self, phase: str):
        """Run a block in ``phase`` ("simulating", "mapping" or "saving"); then act on a
        deferred signal of a "saving" block."""
        prev, self.phase = self.phase, phase
        try:
            yield self
        finally:
            self.phase = prev
        if phase == "saving":
            self.check()

    def check(self) -> None:
        """Raise :class:`Interrupted` if a signal arrived."""
        if self.received is not None:
            raise Interrupted(self.received)

    def wrap(self, controller):
        """The controller, raising :class:`Interrupted` at the step after a signal."""
        return _Watched(controller, self)

    def mark(self, result) -> bool:
        """Relabel a result the simulator stopped because of a signal; True if it did."""
        if self.received is None or "Interrupted" not in result.status:
            return False
        t = float(result.t[-1]) if result.t.size else 0.0
        result.status = f"interrupted: {self.received} at t = {t:.4f} s"
        return True


def run_map(guard: SignalGuard, run) -> list:
    """``run(stop)`` (a map taking ``stop``: :func:`visadapt.experiments.parallel.map_parallel`)
    in the "mapping" phase: its rows, all of them, or those done when a signal stopped it
    (then ``guard.received`` names the signal; write them, and :meth:`SignalGuard.check` exits)."""
    try:
        with guard.during("mapping"):
            return run(lambda: guard.received is not None)
    except Interrupted as exc:
        rows = getattr(exc, "rows", None)
        if rows is None:
            raise
        guard.received = guard.received or exc.signal_name
        return rows


def partial_note(guard: SignalGuard, done: int, total: int, what: str, path: str) -> None:
    """One line on stderr when a signal stopped a map: how many of its runs ``path`` holds."""
    import sys

    if guard.received is not None and done < total:
        print(f"visadapt: {guard.received}: {done} of {total} {what} done, written to {path}",
              file=sys.stderr)


class _Watched:
    """Forwards everything to the controller; its step entry points check the guard first."""

    def __init__(self, controller, guard: SignalGuard):
        object.__setattr__(self, "_ctrl", controller)
        object.__setattr__(self, "_guard", guard)

    def __getattr__(self, name):
        attr = getattr(self._ctrl, name)
        if name in ("step", "step_unchecked"):
            guard = self._guard

            def step(*args, **kwargs):
                if guard.received is not None:
                    raise Interrupted(guard.received)
                return attr(*args, **kwargs)

            return step
        return attr

    def __setattr__(self, name, value) -> None:
        setattr(self._ctrl, name, value)
