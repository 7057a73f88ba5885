"""No compiling in the control loop: the compiled kernels built (or loaded) before it runs.

With the ``fast`` extra the laws run Numba-compiled kernels, cached on disk
(``~/.cache/visadapt``). Compiling them takes minutes on a cold cache; loading them from a
warm cache takes about a second per process. Neither may happen inside a control loop:

* :func:`warmup` (``visadapt warmup``, run by ``scripts/install.sh``) compiles every kernel
  the three laws use, in both modes, into the cache;
* :class:`~visadapt.servo.ServoLoop` loads its law's kernels when it is BUILT
  (:func:`warm_law`), so that :meth:`~visadapt.servo.ServoLoop.start` only builds the
  controller (milliseconds); if the cache was cold it says so with a :class:`CompileWarning`
  naming the command that avoids it.

Compilation is detected from the cache itself: files added to Numba's cache folder while
the kernels were loaded.
"""

from __future__ import annotations

import os
import time
import warnings

import numpy as np
from numpy.linalg import LinAlgError

from .._numerics.jit import compiled, numba_available, resolve
from ..errors import VisadaptError
from .tick_limits import warm_tick

__all__ = ["CompileWarning", "warm_law", "warmup"]


#: the (law, mode, several points) whose kernels this process has loaded
_WARM: set = set()


class CompileWarning(UserWarning):
    """Numba compiled kernels outside ``visadapt warmup`` (a cold cache)."""


def _cache_files() -> set[str]:
    """Every file under Numba's cache folder (its index and data files sit in sub-folders)."""
    import numba

    folder = numba.config.CACHE_DIR
    if not folder:
        return set()
    return {os.path.join(root, name) for root, _, names in os.walk(folder) for name in names}


def warm_law(setup, kind: str, target, control_period: float, q=None, x=None, *,
             warn: bool = True) -> tuple[float, bool]:
    """Load (or compile) the kernels of law ``kind`` now: one controller built from
    ``setup`` at configuration ``q`` (default: mid-limits) and image ``x`` [px] (default:
    the target's start), its constructor stepping once on dummy inputs. Returns
    ``(seconds, compiled)``; warns (:class:`CompileWarning`) when it compiled and ``warn``.
    Nothing to do without Numba, or when this process loaded the law's kernels already."""
    if resolve(setup.options.get("backend", "auto")) != "numba":
        return 0.0, False
    key = (kind, setup.mode, setup.image.robot.n_features > 1)
    if key in _WARM:  # loaded in this process already
        return 0.0, False
    if q is None:
        lo, hi = setup.image.robot.model.lowerPositionLimit, setup.image.robot.model.upperPositionLimit
        q = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)
    x = np.asarray(target(0.0)[0] if x is None else x, dtype=float)
    t0 = time.perf_counter()
    compiled()  # sets Numba's cache folder
    before = _cache_files()
    warm_tick()  # (the servo tick's checks)
    try:
        setup.build(kind, q, x, target, control_period)
    except (VisadaptError, LinAlgError):  # a set-up start() refuses: compiled all the same
        pass
    seconds = time.perf_counter() - t0
    did = bool(_cache_files() - before)
    _WARM.add(key)
    if did and warn:
        warnings.warn(f"compiled the {kind} law's kernels ({seconds:.1f} s) while building the "
                      "servo loop: run 'visadapt warmup' once after installing, so that no "
                      "loop compiles", CompileWarning, stacklevel=3)
    return seconds, did


def warmup(robots=("paper_3dof", "fr3")) -> list[dict]:
    """Compile the kernels of the three laws in both modes on ``robots`` (one and four
    feature points: the one-point and the least-squares paths) into the cache. Returns one
    row per build: robot, law, mode, seconds, compiled."""
    from ..camera.pinhole import PinholeCamera
    from ..model.robot import load_robot
    from .build import LawSetup

    if not numba_available():
        return []
    rows = []
    square = [[0.0, 0.0, 0.0], [0.04, 0.0, 0.0], [0.04, 0.04, 0.0], [0.0, 0.04, 0.0]]
    for name in robots:
        for features in ([[0.0, 0.0, 0.0]], square):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                robot = load_robot(name, features=features)
            lo, hi = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
            q = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0) + 0.1
            p = robot.feature_positions(q)
            cam = PinholeCamera.look_at(eye=p.mean(0) + [1.0, 0.4, 0.6], target=p.mean(0),
                                        fx=800)
            x = cam.project(p, check=False).ravel()
            for mode in ("robust", "paper"):
                for law in ("inverse-jacobian", "transpose-jacobian", "kinematic"):
                    try:
                        setup = LawSetup.nominal(robot, cam, law, mode=mode)
                    except VisadaptError:  # e.g. the paper's law on too many points
                        continue
                    target = setup.target(x + 5.0, x.size)
                    s, did = warm_law(setup, law, target, 0.001, q, x, warn=False)
                    rows.append({"robot": name, "points": len(features), "law": law,
                                 "mode": mode, "seconds": s, "compiled": did})
    return rows
