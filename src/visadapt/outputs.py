"""Output folders of the CLI: checked before anything runs, one writer at a time, never mixed.

:class:`OutputFolder` (a context manager) is entered *before* any simulation:

* the path must be a folder or creatable as one (not a file, not inside a file) and
  writable; otherwise :class:`~visadapt.errors.OutputError` right away;
* a lock file (``.visadapt.lock``, created with ``O_EXCL``, holding the pid) refuses a second
  run into the same folder while the first is alive (a lock left by a dead process is taken
  over);
* a folder that is not empty is refused, unless ``overwrite``: then the files of the
  previous visadapt run (controller sub-folders holding only ``summary.json``,
  ``result.npz`` and ``*.png``; ``comparison.png``; ``run.json``) are removed first, so old
  and new results never mix; anything else in the folder is refused even then;
* ``run.json`` records the run: ``running`` while it runs, then ``finished``,
  ``interrupted`` or ``failed``, with the command line.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time

from .errors import OutputError, short
from .simulation.storage import atomic_write

LOCK = ".visadapt.lock"
MANIFEST = "run.json"
CONTROLLER_DIRS = ("inverse-jacobian", "transpose-jacobian", "kinematic")
_OWN_FILES = ("summary.json", "result.npz")
MAX_PATH = 4096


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
    """The CLI's output folder (module docstring). Use as ``with OutputFolder(p) as out:``."""

    def __init__(self, path, overwrite: bool = False):
        self.path = os.path.abspath(check_path(path))
        self.overwrite = bool(overwrite)
        self._locked = False

    # -- entering -------------------------------------------------------------------------------
    def __enter__(self) -> OutputFolder:
        self._make()
        self._lock()
        try:
            self._clear()
            self.record("running")
        except BaseException:
            self._unlock()
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self.record("finished")
            else:
                from .errors import Interrupted

                interrupted = isinstance(exc, Interrupted | KeyboardInterrupt)
                self.record("interrupted" if interrupted else "failed",
                            error=None if interrupted else f"{exc_type.__name__}: {exc}")
        except OutputError:
            pass
        finally:
            self._unlock()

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

    def _clear(self) -> None:
        entries = sorted(n for n in os.listdir(self.path) if n != LOCK)
        if not entries:
            return
        if not self.overwrite:
            raise OutputError(self.path, f"is not empty ({_few(entries)}); add --overwrite to "
                                         "replace the previous visadapt run there, or choose an "
                                         "empty or new --out")
        foreign = [n for n in entries if not self._is_artifact(n)]
        if foreign:
            raise OutputError(self.path, f"holds files visadapt did not write ({_few(foreign)}); "
                                         "--overwrite only replaces a previous visadapt run: "
                                         "choose an empty or new --out")
        for n in entries:
            full = os.path.join(self.path, n)
            try:
                shutil.rmtree(full) if os.path.isdir(full) else os.remove(full)
            except OSError as exc:
                raise OutputError(self.path, f"cannot remove the old '{n}' ({exc})") from None

    def _is_artifact(self, name: str) -> bool:
        full = os.path.join(self.path, name)
        if os.path.islink(full):
            return False
        if name in CONTROLLER_DIRS:
            return os.path.isdir(full) and _is_artifact_dir(full)
        return name in ("comparison.png", MANIFEST) and os.path.isfile(full)

    # -- while running --------------------------------------------------------------------------
    def sub(self, name: str) -> str:
        """Path of a sub-folder (a controller's results)."""
        return os.path.join(self.path, name)

    def record(self, status: str, **extra) -> None:
        """Write ``run.json`` (atomically)."""
        payload = {"status": status, "pid": os.getpid(), "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                   "argv": [short(a, 300)[1:-1] for a in sys.argv[1:]][:100], **extra}
        atomic_write(os.path.join(self.path, MANIFEST),
                     (json.dumps(payload, indent=2) + "\n").encode("utf-8"))


def _few(names, limit: int = 5) -> str:
    shown = ", ".join(short(n, 60) for n in names[:limit])
    return shown + (f", ... ({len(names) - limit} more)" if len(names) > limit else "")
