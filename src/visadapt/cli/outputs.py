"""Output folders of the CLI: checked before anything runs, one writer at a time, never mixed,
and a rerun replaces the previous run only once the new one is complete.

:class:`OutputFolder` (a context manager) is entered *before* any simulation:

* the path must be a folder or creatable as one (not a file, not inside a file) and
  writable; otherwise :class:`~visadapt.errors.OutputError` right away;
* a lock file (``.visadapt.lock``, created with ``O_EXCL``, holding the pid) refuses a second
  run into the same folder while the first is alive (a lock left by a dead process is taken
  over);
* a new or empty folder is written in place;
* a folder holding a previous visadapt run (controller sub-folders holding only
  ``summary.json``, ``result.npz``, ``vision_frames.npz`` and ``*.png``; ``comparison.png``;
  ``run.json``) *of the same command* (``run.json``'s ``command``) is replaced: the new run is written into the
  hidden sibling ``.<name>.visadapt-new`` and swapped in when complete (one atomic
  ``renameat2(RENAME_EXCHANGE)`` on Linux, else two renames), so the old result stays
  readable until then; a note on stderr and ``run.json``'s ``replaced`` say what was
  replaced. A run of another command (or without ``run.json``) is replaced only with
  ``overwrite`` (``--overwrite``); anything else in the folder is always refused;
* a rerun that fails leaves the old result untouched (the staging folder is removed); one
  that is interrupted leaves it untouched too and keeps its partial results in the hidden
  sibling ``.<name>.visadapt-interrupted`` (named on stderr);
* ``run.json`` records the run: ``running`` while it runs, then ``finished``,
  ``interrupted`` or ``failed``, with the command, its laws' statuses and the exit code
  (:mod:`visadapt.cli.outcome`).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import time

from ..errors import Interrupted, OutputError, short
from ..runtime.storage import atomic_write
from .outcome import exit_code

LOCK = ".visadapt.lock"
MANIFEST = "run.json"
CONTROLLER_DIRS = ("inverse-jacobian", "transpose-jacobian", "kinematic")
_OWN_FILES = ("summary.json", "result.npz", "vision_frames.npz")
MAX_PATH = 4096
STAGING = ".visadapt-new"
KEPT = ".visadapt-interrupted"
_COMMANDS = ("paper", "run", "sweep", "envelope", "bench", "compare")


def _is_artifact_dir(path: str) -> bool:
    try:
        names = os.listdir(path)
    except OSError:
        return False
    return all(n in _OWN_FILES or n.endswith(".png") or (n.startswith(".") and n.endswith(".tmp"))
               for n in names)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except (OverflowError, ValueError, OSError):
        return False
    return True


def check_path(path, what: str = "--out") -> str:
    """``path`` as a string, or :class:`OutputError` (not a string, too long, NUL byte)."""
    if not isinstance(path, str | os.PathLike):
        raise OutputError(short(path), f"{what} must be a folder path (a string)")
    path = os.fspath(path)
    if not path or len(path) > MAX_PATH or "\0" in path:
        raise OutputError(path[:200], f"{what} must be a non-empty path of at most {MAX_PATH} "
                                      "characters without NUL bytes")
    return path


class OutputFolder:
    """The CLI's output folder (module docstring). Use as ``with OutputFolder(p) as out:``;
    write into :meth:`sub`, report each law's status with :meth:`note_status`.

    Args:
        path: the folder.
        overwrite: also replace a previous visadapt run of another command (or one without
            ``run.json``); a rerun of the same command needs no flag.
        command: the visadapt command writing ("paper", "run", ...), recorded in ``run.json``
            and compared with the previous run's.
    """

    def __init__(self, path, overwrite: bool = False, command: str | None = None):
        self.path = os.path.abspath(check_path(path))
        self.write_path = self.path
        self.overwrite = bool(overwrite)
        self.command = command
        self.replaced: dict | None = None
        self.statuses: dict[str, str] = {}
        self._locked = False

    @property
    def staged(self) -> bool:
        """Whether this run is written aside (it replaces a previous run when complete)."""
        return self.write_path != self.path

    # -- entering -------------------------------------------------------------------------------
    def __enter__(self) -> OutputFolder:
        self._make()
        self._lock()
        try:
            self._prepare()
            self.record("running")
        except BaseException:
            self._discard_staging()
            self._unlock()
            raise
        if self.replaced is not None:
            r = self.replaced
            print(f"visadapt: replacing the previous 'visadapt {r['command'] or '?'}' run in "
                  f"{self.path} ({r['status'] or 'status unknown'}, {r['time'] or 'time unknown'}); "
                  "it stays there until the new run is complete", file=sys.stderr)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        interrupted = exc_type is not None and issubclass(exc_type, Interrupted | KeyboardInterrupt)
        status = ("finished" if exc_type is None else "interrupted" if interrupted else "failed")
        try:
            self.record(status, **({} if exc_type is None or interrupted
                                   else {"error": f"{exc_type.__name__}: {exc}"}))
            if self.staged:
                if exc_type is None:
                    with _signals_held():
                        _swap(self.write_path, self.path)
                    self.write_path = self.path
                else:
                    self._keep_or_discard(interrupted)
        except OutputError as err:
            if exc_type is None:
                raise
            print(f"visadapt: warning: {err}", file=sys.stderr)
        finally:
            self._unlock()

    def _prepare(self) -> None:
        """In place for a new or empty folder; staged beside it for a rerun (module doc)."""
        entries = sorted(n for n in os.listdir(self.path) if n != LOCK)
        if not entries:
            return
        foreign = [n for n in entries if not self._is_artifact(n)]
        if foreign:
            raise OutputError(self.path, f"holds files visadapt did not write ({_few(foreign)}); "
                                         "visadapt only replaces a previous visadapt run: "
                                         "choose an empty or new --out")
        previous = _read_manifest(os.path.join(self.path, MANIFEST))
        kind = previous.get("command") or _command_of(previous.get("argv"))
        if not self.overwrite and (not previous or kind != self.command):
            what = (f"a 'visadapt {kind}' run" if kind else "a run of another command" if previous
                    else "visadapt results without a run.json (their command is unknown)")
            this = f"'visadapt {self.command}'" if self.command else "this command's"
            raise OutputError(self.path, f"holds {what}, not a {this} run: choose another "
                                         "--out, or add --overwrite to replace it")
        self.replaced = {"command": kind, "status": previous.get("status"),
                         "time": previous.get("time"), "argv": previous.get("argv"),
                         "entries": entries}
        self.write_path = self._sibling(STAGING)
        _clear_own(self.write_path)
        try:
            os.mkdir(self.write_path)
        except OSError as exc:
            self.write_path = self.path
            raise OutputError(self.path, "cannot write the new run beside the old one "
                                         f"({exc.strerror or exc}); choose an empty or new --out"
                              ) from None

    def _sibling(self, suffix: str) -> str:
        parent, name = os.path.split(self.path)
        return os.path.join(parent, f".{name}{suffix}")

    def _keep_or_discard(self, interrupted: bool) -> None:
        """A staged run that did not finish: its partial results kept (interrupted) or removed
        (failed); the previous run is untouched either way."""
        if not interrupted:
            self._discard_staging()
            print(f"visadapt: the previous run in {self.path} is unchanged", file=sys.stderr)
            return
        kept = self._sibling(KEPT)
        _clear_own(kept)
        os.rename(self.write_path, kept)
        self.write_path = self.path
        print(f"visadapt: the previous run in {self.path} is unchanged; the partial results of "
              f"the interrupted run are in {kept}", file=sys.stderr)

    def _discard_staging(self) -> None:
        if self.staged:
            shutil.rmtree(self.write_path, ignore_errors=True)
            self.write_path = self.path

    def _make(self) -> None:
        p = self.path
        if os.path.exists(p) and not os.path.isdir(p):
            raise OutputError(p, "is a file, not a folder; choose another --out")
        parent = os.path.dirname(p)
        while parent and not os.path.exists(parent):
            parent = os.path.dirname(parent) if os.path.dirname(parent) != parent else ""
        if parent and not os.path.isdir(parent):
            raise OutputError(p, f"lies inside '{parent}', which is a file")
        try:
            os.makedirs(p, exist_ok=True)
        except OSError as exc:
            raise OutputError(p, f"cannot create it ({exc.strerror or exc})") from None
        if not os.access(p, os.W_OK | os.X_OK):
            raise OutputError(p, "is not writable")

    def _lock(self) -> None:
        lock = os.path.join(self.path, LOCK)
        for _ in range(2):
            try:
                fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                try:
                    with open(lock, encoding="utf-8") as fh:
                        pid = int(fh.read().strip() or 0)
                except (OSError, ValueError):
                    pid = 0
                if pid and pid != os.getpid() and _pid_alive(pid):
                    raise OutputError(self.path, f"another visadapt run (pid {pid}) is writing "
                                                 "into it; wait for it or choose another --out (if "
                                                 f"no run is active, remove {LOCK} there)") from None
                try:  # stale lock of a dead process
                    os.remove(lock)
                except FileNotFoundError:
                    pass
                except OSError as exc:
                    raise OutputError(self.path, f"cannot remove a stale lock ({exc})") from None
                continue
            except OSError as exc:
                raise OutputError(self.path, f"is not writable ({exc.strerror or exc})") from None
            with os.fdopen(fd, "w") as fh:
                fh.write(str(os.getpid()))
            self._locked = True
            return
        raise OutputError(self.path, "could not take the lock (another run took it meanwhile)")

    def _unlock(self) -> None:
        if self._locked:
            try:
                os.remove(os.path.join(self.path, LOCK))
            except OSError:
                pass
            self._locked = False

    def _is_artifact(self, name: str) -> bool:
        return _is_artifact(self.path, name)

    # -- while running --------------------------------------------------------------------------
    def sub(self, name: str) -> str:
        """Path of a file or sub-folder (a controller's results) of the run being written (the
        staging folder while a rerun is in progress)."""
        return os.path.join(self.write_path, name)

    def partial_path(self, name: str) -> str:
        """Where ``sub(name)`` of an interrupted run is kept (module docstring)."""
        return os.path.join(self._sibling(KEPT) if self.staged else self.path, name)

    def note_status(self, law: str, status: str) -> None:
        """Record the summary status of ``law`` (``run.json``'s ``laws``, :attr:`exit_code`)."""
        self.statuses[law] = str(status)

    @property
    def exit_code(self) -> int:
        """The command's exit code: the worst of the noted statuses (:mod:`visadapt.cli.outcome`)."""
        return exit_code(self.statuses.values())

    def record(self, status: str, **extra) -> None:
        """Write ``run.json`` (atomically) into the folder being written."""
        payload = {"status": status, "command": self.command, "pid": os.getpid(),
                   "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                   "argv": [short(a, 300)[1:-1] for a in sys.argv[1:]][:100]}
        if self.statuses:
            payload.update(laws=dict(self.statuses), exit_code=self.exit_code)
        if self.replaced is not None:
            payload["replaced"] = self.replaced
        payload.update(extra)
        atomic_write(os.path.join(self.write_path, MANIFEST),
                     (json.dumps(payload, indent=2) + "\n").encode("utf-8"))


def _is_artifact(folder: str, name: str) -> bool:
    """Whether entry ``name`` of ``folder`` is a file or folder a visadapt run writes."""
    full = os.path.join(folder, name)
    if os.path.islink(full):
        return False
    if name in CONTROLLER_DIRS:
        return os.path.isdir(full) and _is_artifact_dir(full)
    return name in ("comparison.png", MANIFEST) and os.path.isfile(full)


def _clear_own(path: str) -> None:
    """Remove ``path`` (a staging or kept folder of an earlier run) if it holds only what a
    visadapt run writes; :class:`OutputError` if it holds anything else."""
    if not os.path.lexists(path):
        return
    ok = os.path.isdir(path) and not os.path.islink(path) and all(
        n == LOCK or _is_artifact(path, n) for n in os.listdir(path))
    if not ok:
        raise OutputError(path, "holds files visadapt did not write; move them away to run here")
    shutil.rmtree(path)


def _read_manifest(path: str) -> dict:
    """``run.json`` of a previous run as a dict ({} if absent or unreadable)."""
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _command_of(argv) -> str | None:
    """The visadapt command in a recorded argv (the first word not starting with '-'), for a
    ``run.json`` written before it recorded ``command``."""
    for word in argv if isinstance(argv, list) else ():
        if isinstance(word, str) and not word.startswith("-"):
            return word if word in _COMMANDS else None
    return None


def _exchange(a: str, b: str) -> bool:
    """Swap the paths ``a`` and ``b`` in one atomic step (Linux ``renameat2`` with
    ``RENAME_EXCHANGE``); False where that is not available (then nothing changed)."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    return fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0


def _swap(new: str, path: str) -> None:
    """Put the complete run ``new`` at ``path`` and remove the run it replaces (its lock goes
    with it; ``new`` gets this process's lock first, so the folder is never unlocked)."""
    try:
        shutil.copyfile(os.path.join(path, LOCK), os.path.join(new, LOCK))
    except OSError as exc:
        raise OutputError(new, f"cannot lock the new run ({exc.strerror or exc})") from None
    if _exchange(new, path):
        shutil.rmtree(new, ignore_errors=True)  # now the old run
        return
    old = os.path.join(os.path.dirname(path), f".{os.path.basename(path)}.visadapt-old")
    try:
        _clear_own(old)
        os.rename(path, old)
    except OSError as exc:
        raise OutputError(path, f"cannot move the previous run aside ({exc}); the new run is in "
                                f"{new}") from None
    try:
        os.rename(new, path)
    except OSError as exc:
        os.rename(old, path)
        raise OutputError(path, f"cannot move the new run in ({exc}); it is in {new}") from None
    shutil.rmtree(old, ignore_errors=True)


class _signals_held:
    """Hold SIGINT and SIGTERM back for a block (delivered after it; main thread, POSIX)."""

    def __enter__(self):
        self._held = hasattr(signal, "pthread_sigmask")
        if self._held:
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        return self

    def __exit__(self, *exc) -> None:
        if self._held:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})


def _few(names, limit: int = 5) -> str:
    shown = ", ".join(short(n, 60) for n in names[:limit])
    return shown + (f", ... ({len(names) - limit} more)" if len(names) > limit else "")
