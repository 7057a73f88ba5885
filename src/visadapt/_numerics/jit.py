"""One source, two backends: the controllers' arithmetic as plain numpy or compiled by Numba.

Functions marked :func:`kernel` are ordinary Python functions written in the subset of numpy
that Numba compiles. They *are* the implementation: the ``"numpy"`` backend calls them as
they are, the ``"numba"`` backend calls the same source compiled. :func:`compiled` executes
each module of :data:`KERNEL_MODULES` a second time into a fresh module object and replaces
every marked function there by ``numba.njit`` of itself, so that kernels calling kernels call
the compiled versions; the original modules stay plain Python. Nothing is duplicated by hand
and nothing is guessed: a caller asks for a backend (:func:`backend`).

Numba is an optional extra (``pip install -e '.[fast]'`` in the clone), imported on the first request
for the compiled backend, never at ``import visadapt``. Compiled code is cached on disk in a
folder named after a hash of the kernel sources (``$NUMBA_CACHE_DIR`` or
``~/.cache/visadapt``), so editing any kernel invalidates every cached function that may have
inlined it (Numba's own cache only tracks the file of the function itself); folders of other
kernel sources unused for 30 days are removed.

A kernel found in that cache is loaded without Numba's lowering registries
(:func:`_lean_cache_loads`): they are only needed to compile, and importing them cost about
as much as loading every kernel of a run; a kernel that must compile still loads them first.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import types
from pathlib import Path

from ..errors import InputError

#: Modules whose :func:`kernel` functions make up the compiled backend (callees first).
KERNEL_MODULES = (
    "visadapt._numerics.linalg",
    "visadapt._numerics.absent",
    "visadapt.adaptation.modifications",
    "visadapt.adaptation.leakage",
    "visadapt.adaptation.parameter_sets",
    "visadapt.adaptation.small_solvers",
    "visadapt.adaptation.consistency",
    "visadapt.laws.robust",
    "visadapt.regressors.kinematic",
    "visadapt.regressors.slotine_li",
    "visadapt.laws.torque",
    "visadapt.laws.image_model",
    "visadapt.laws.reference",
    "visadapt.laws.estimate_rates",
    "visadapt.laws.gradient",
    "visadapt.laws.noise_bias",
    "visadapt.laws.joint_limits",
    "visadapt.laws.law",
    "visadapt.sim.integrators",
    "visadapt.camera.features",
    "visadapt.servo.tick_limits",
    "visadapt.servo.log_row",
)

BACKENDS = ("auto", "numba", "numpy")

_COMPILED: dict[str, types.ModuleType] | None = None

#: LLVM may reassociate sums (so reductions vectorise) and fuse multiply-adds; no flag that
#: assumes finite values, so NaN and infinity propagate as in numpy (the guards rely on it).
#: Results differ from the numpy backend by rounding only (tests/test_backends.py).
_FASTMATH = {"reassoc", "contract", "nsz"}

# The kernels keep the GIL (``nogil=False``): each one runs for microseconds, and releasing
# it at every call hands the interpreter to any waiting thread (a simulator or camera thread
# in the process) in the middle of a control tick, which then waits for that thread's turn.


def kernel(fn):
    """Mark ``fn`` as part of the compiled backend (it stays a plain function here)."""
    fn.__visadapt_kernel__ = True
    return fn


def compiled_as(plain):
    """Give the kernel ``plain`` another source for the compiled backend only.

    For numpy primitives Numba lacks (a batched ``matmul``): the decorated function computes
    the same thing with loops; tests compare the two backends."""

    def mark(fn):
        plain.__visadapt_numba__ = fn
        return fn

    return mark


_INSTALLED: bool | None = None  # whether Numba can be imported (looked up once)


def numba_available() -> bool:
    """Numba is installed and not disabled by ``VISADAPT_NUMBA=0`` (read at each call)."""
    global _INSTALLED
    if os.environ.get("VISADAPT_NUMBA", "1").strip().lower() in ("0", "false", "no", "off"):
        return False
    if _INSTALLED is None:
        _INSTALLED = importlib.util.find_spec("numba") is not None
    return _INSTALLED


def resolve(name: str = "auto") -> str:
    """The backend a request means: ``"auto"`` is ``"numba"`` when available, else ``"numpy"``.

    Raises:
        InputError: an unknown name, or ``"numba"`` requested without Numba.
    """
    if name not in BACKENDS:
        raise InputError(f"unknown backend {name!r}; valid: {', '.join(BACKENDS)}")
    if name == "auto":
        return "numba" if numba_available() else "numpy"
    if name == "numba" and not numba_available():
        raise InputError("backend 'numba' needs the 'fast' extra (pip install -e '.[fast]' in the clone) "
                         "and VISADAPT_NUMBA not set to 0")
    return name


def backend(module: str, name: str = "auto") -> types.ModuleType:
    """The module ``module`` (one of :data:`KERNEL_MODULES`) for backend ``name``."""
    if resolve(name) == "numpy":
        return importlib.import_module(module)
    return compiled()[module]


def _cache_dir() -> str:
    digest = hashlib.sha256(Path(__file__).read_bytes())  # the compile options live here
    for name in KERNEL_MODULES:
        digest.update(Path(importlib.util.find_spec(name).origin).read_bytes())
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
        "visadapt")
    return os.path.join(base, "numba-" + digest.hexdigest()[:16])


#: a kernel-source cache folder not used for this long is removed by a new one [s]
STALE_CACHE_AGE = 30 * 86400.0


def _prune_stale_caches(current: str) -> None:
    """Remove sibling ``numba-<hash>`` folders of ``current`` (other kernel sources: older
    versions) not used for :data:`STALE_CACHE_AGE`; the current one is touched. Best effort:
    a folder in use by another installation keeps its recent modification time."""
    import shutil
    import time

    parent = os.path.dirname(current)
    try:
        os.makedirs(current, exist_ok=True)
        os.utime(current)
        entries = os.listdir(parent)
    except OSError:
        return
    now = time.time()
    for name in entries:
        path = os.path.join(parent, name)
        if not name.startswith("numba-") or path == current:
            continue
        try:
            if now - os.stat(path).st_mtime > STALE_CACHE_AGE:
                shutil.rmtree(path, ignore_errors=True)
        except OSError:
            continue


def _load_cached(cache, sig, target_context):
    """Numba's ``FunctionCache.load_overload`` without its ``target_context.refresh()``.

    The refresh imports and installs every lowering registry of Numba (its array, linalg,
    random, typed-container and datetime implementations), which only compiling uses: a
    cached kernel is object code linked against Numba's runtime, so only the runtime is
    initialised here. When the cache has no entry this returns None and Numba compiles,
    refreshing the context in its compiler pipeline first (as without this loader)."""
    from numba.core.runtime import rtsys

    rtsys.initialize(target_context)  # the runtime (NRT) the object code calls
    with cache._guard_against_spurious_io_errors():
        return cache._load_overload(sig, target_context)


def _lean_cache_loads(dispatcher):
    """``dispatcher`` with its cached overloads loaded by :func:`_load_cached`; unchanged when
    its cache is not Numba's function cache as :func:`_load_cached` knows it (caching off, or
    another Numba version). Returns ``dispatcher``."""
    cache = getattr(dispatcher, "_cache", None)
    if all(hasattr(cache, a) for a in ("load_overload", "_load_overload",
                                       "_guard_against_spurious_io_errors")):
        cache.load_overload = types.MethodType(_load_cached, cache)
    return dispatcher


def compiled() -> dict[str, types.ModuleType]:
    """The compiled copies of :data:`KERNEL_MODULES`, by module name (built once)."""
    global _COMPILED
    if _COMPILED is not None:
        return _COMPILED
    if not numba_available():
        raise InputError("the compiled backend needs Numba (pip install -e '.[fast]' in the clone)")
    import numba

    numba.config.CACHE_DIR = cache = _cache_dir()  # read when each dispatcher sets up its cache
    _prune_stale_caches(cache)
    copies: dict[str, types.ModuleType] = {}
    for name in KERNEL_MODULES:
        spec = importlib.util.find_spec(name)
        mod = importlib.util.module_from_spec(spec)  # same __name__: relative imports work
        spec.loader.exec_module(mod)
        copies[name] = mod
    jitted = {}
    for name, mod in copies.items():  # the module's own kernels, compiled
        for attr, value in list(vars(mod).items()):
            if getattr(value, "__visadapt_kernel__", False) and value.__module__ == name:
                source = getattr(value, "__visadapt_numba__", value)
                jitted[name, attr] = mod.__dict__[attr] = _lean_cache_loads(numba.njit(
                    cache=True, nogil=False, error_model="numpy", fastmath=_FASTMATH)(source))
    for mod in copies.values():  # kernels imported from another kernel module
        for attr, value in list(vars(mod).items()):
            key = (getattr(value, "__module__", None), getattr(value, "__name__", None))
            if getattr(value, "__visadapt_kernel__", False) and key in jitted:
                mod.__dict__[attr] = jitted[key]
    _COMPILED = copies
    return copies
