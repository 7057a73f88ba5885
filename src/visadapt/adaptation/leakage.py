"""Leakage that vanishes inside the parameter set: switching-sigma (Ioannou & Sun, *Robust
Adaptive Control*, 1996, sec. 8.4.1 / 8.5.3), coordinate by coordinate on a box.

The set is a box ``|a_i - c_i| <= r_i`` the truth is known to lie in: for a_z and a_z_perp
the box of the declared tolerances (:class:`~visadapt.adaptation.parameter_sets.KinematicBox`),
for the dynamic estimates the physical bounds ``|a_i| <= b_i`` of the URDF's mass and size
(:meth:`~visadapt.regressors.dynamic.DynamicRegressor.physical_bounds`, centre 0). With
``e_i = a_hat_i - c_i`` the rate of each estimate gains ``-sigma_i e_i``,

    sigma_i = 0                          if |e_i| <= r_i   (inside the set: no leak),
            = sigma0 (|e_i| / r_i - 1)   if r_i < |e_i| <= 2 r_i,
            = sigma0                     beyond,

continuous in a_hat. **The radius is not tuned**: it is the set's own half-width. sigma0
[1/s] only sets how fast an estimate beyond twice the set is pulled back (the controllers use
the image gain alpha).

**What it does to Theorem 1: kept.** With a diagonal Gamma the Lyapunov term
``1/2 Da^T Gamma^-1 Da`` (``Da = a_hat - a = e - d``, ``d = a - c``, ``|d_i| <= r_i``) gains
``-sum_i sigma_i Da_i e_i / Gamma_ii``, and ``Da_i e_i = e_i^2 - d_i e_i >= |e_i| (|e_i| -
|d_i|) >= 0`` whenever ``sigma_i > 0`` (then ``|e_i| > r_i >= |d_i|``): V-dot <= 0 everywhere,
the published law unchanged inside the set, and outside it every coordinate is pulled back,
bounded whatever drives it (noise, unmodelled dynamics). Unlike a fixed sigma-modification,
no residual set: inside the set the leak is exactly zero. The per-coordinate form needs the
metric of V to separate by coordinate (a diagonal Gamma; the controllers refuse another with
the leakage on); a gain-ramp factor ``rho(t) Gamma`` changes no sign.
"""

from __future__ import annotations

import numpy as np

from .._numerics.jit import compiled_as, kernel

__all__ = ["add_switching_leak", "leak_set", "switching_factor"]


@kernel
def switching_factor(ratio: float) -> float:
    """``sigma_i / sigma0`` at ``ratio = |e_i| / r_i``: 0 up to 1, ``ratio - 1`` up to 2, then 1."""
    if ratio <= 1.0:
        return 0.0
    return min(ratio - 1.0, 1.0)


@kernel
def add_switching_leak(out: np.ndarray, a: np.ndarray, leak: np.ndarray, sigma0: float) -> float:
    """Switching-sigma in place: ``out_i -= sigma_i (a_i - c_i)`` (module docstring) for the
    set ``leak`` (2, m): its centre c and half-widths r. Off when ``sigma0 <= 0``. Returns the
    largest ``sigma_i`` [1/s] (0: every estimate inside the set, the law untouched)."""
    if sigma0 <= 0.0:
        return 0.0
    e = a - leak[0]
    outside = np.flatnonzero(~(np.abs(e) <= leak[1]))  # the common case: none (inside, no leak)
    if outside.size == 0:
        return 0.0
    e, r = e[outside], leak[1][outside]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.abs(e) / r  # switching_factor's, elementwise
    factor = np.where(r > 0.0, np.where(ratio <= 1.0, 0.0, np.minimum(ratio - 1.0, 1.0)), 1.0)
    s = sigma0 * factor
    out[outside] -= s * e
    return float(np.max(s, where=s > 0.0, initial=0.0))


@compiled_as(add_switching_leak)
def _add_switching_leak_loops(out, a, leak, sigma0):  # no temporary arrays
    if sigma0 <= 0.0:
        return 0.0
    top = 0.0
    for i in range(a.size):
        e, r = a[i] - leak[0, i], leak[1, i]
        if abs(e) <= r:  # the common case: inside, no leak
            continue
        s = sigma0 * (switching_factor(abs(e) / r) if r > 0.0 else 1.0)
        out[i] -= s * e
        top = max(top, s)
    return top


def leak_set(lower, upper) -> np.ndarray:
    """The (2, m) ``[centre, half-width]`` of the box ``[lower, upper]``."""
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    return np.ascontiguousarray(np.stack([0.5 * (lo + hi), 0.5 * (hi - lo)]))
