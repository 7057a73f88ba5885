"""Interim: the simulator's two compiled helpers (integrators, sensors) still use this
in-place rebinding; they move to :mod:`visadapt._jit` with the simulator's restructuring."""

from __future__ import annotations

from .._jit import numba_available

AVAILABLE = numba_available()
_REGISTRY: list[tuple[dict, str]] = []
_LOADED = False


def _jit(fn):
    """Mark ``fn`` for compilation by :func:`load` (until then it is plain Python)."""
    _REGISTRY.append((fn.__globals__, fn.__name__))
    return fn


def load() -> bool:
    """Compile (or load from Numba's cache) every marked function; returns AVAILABLE."""
    global _LOADED
    if _LOADED or not AVAILABLE:
        return AVAILABLE
    import numba

    for namespace, name in _REGISTRY:
        namespace[name] = numba.njit(cache=True, nogil=True, error_model="numpy")(namespace[name])
    _LOADED = True
    return True
