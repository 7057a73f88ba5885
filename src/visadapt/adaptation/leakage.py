"""Leakage that vanishes inside the parameter set: switching-sigma (Ioannou & Sun, *Robust
Adaptive Control*, 1996, sec. 8.4.1 / 8.5.3).

With ``e = a_hat - a0`` (a0 the initial, nominal estimate) and ``|e|_W^2 = e^T Gamma^-1 e``,
the rate gains ``-sigma_s e`` with

    sigma_s = 0                          if |e|_W <= M0,
            = sigma0 (|e|_W / M0 - 1)    if M0 < |e|_W <= 2 M0,
            = sigma0                     beyond,

continuous in a_hat. **M0 is not tuned**: it is the radius of the set the truth is known to
lie in, ``M0 >= |a - a0|_W`` for the true a (:func:`leak_radius` of the
:class:`~visadapt.adaptation.parameter_sets.KinematicBox` the declared tolerances give, for
a_z and a_z_perp; for the dynamic
estimates the physical bounds ``|a_i| <= b_i`` of the URDF's mass and size,
:meth:`~visadapt.regressors.dynamic.DynamicRegressor.physical_bounds`). sigma0 [1/s] only
sets how fast an estimate beyond ``2 M0`` is pulled back; the controllers use the image gain
alpha.

**What it does to Theorem 1: kept.** The Lyapunov term ``1/2 Da^T Gamma^-1 Da`` (``Da =
a_hat - a = e - d``, ``d = a - a0``) gains ``-sigma_s Da^T Gamma^-1 e``, and
``Da^T Gamma^-1 e >= |e|_W (|e|_W - |d|_W) >= 0`` whenever ``sigma_s > 0`` (then ``|e|_W >
M0 >= |d|_W``): V-dot <= 0 holds everywhere, with the published law unchanged inside the
radius (sigma_s = 0), and outside it the estimates are pulled back, so they stay bounded
whatever drives them (noise, unmodelled dynamics: the classic argument, V-dot < 0 for
``|e|_W`` large). Unlike fixed sigma-modification, no residual set: at convergence inside the
radius the leak is exactly zero. The metric must be the one of V: ``Gamma^-1``, here diagonal
(:func:`add_switching_leak` reads ``1 / Gamma_ii``; the controllers refuse a non-diagonal
gain with the leakage on). A gain-ramp factor ``rho(t) Gamma`` scales ``Gamma^-1`` by
``1/rho`` on both sides of the inequality, so the ramp does not change the argument.
"""

from __future__ import annotations

import math

import numpy as np

from .._numerics.jit import kernel

__all__ = ["add_switching_leak", "leak_radius", "switching_factor"]


@kernel
def switching_factor(ratio: float) -> float:
    """``sigma_s / sigma0`` at ``ratio = |e|_W / M0``: 0 up to 1, ``ratio - 1`` up to 2, then 1."""
    if ratio <= 1.0:
        return 0.0
    return min(ratio - 1.0, 1.0)


@kernel
def add_switching_leak(out: np.ndarray, a: np.ndarray, a0: np.ndarray, Gamma: np.ndarray,
                       radius: float, sigma0: float) -> float:
    """Switching-sigma in place: ``out -= sigma_s (a - a0)`` (module docstring), the norm in
    the metric ``diag(Gamma)^-1`` (entries with ``Gamma_ii = 0`` do not adapt and do not
    count). Off when ``radius <= 0`` or ``sigma0 <= 0``. Returns ``sigma_s`` [1/s] (0: inside
    the radius, the law untouched)."""
    if radius <= 0.0 or sigma0 <= 0.0:
        return 0.0
    d2 = 0.0
    for i in range(a.size):
        g = Gamma[i, i]
        if g > 0.0:
            e = a[i] - a0[i]
            d2 += e * e / g
    if d2 <= radius * radius:  # the common case: no leak, no square root
        return 0.0
    s = sigma0 * switching_factor(math.sqrt(d2) / radius)
    for i in range(a.size):
        out[i] -= s * (a[i] - a0[i])
    return s


def leak_radius(lower, upper, centre, Gamma) -> float:
    """M0 of a box ``[lower, upper]`` around ``centre``: ``max |a - centre|_W`` over it (its
    farthest vertex), ``W = diag(Gamma)^-1`` (0 where ``Gamma_ii = 0``)."""
    g = np.diag(np.asarray(Gamma, dtype=float))
    w = np.divide(1.0, g, out=np.zeros_like(g), where=g > 0)
    c = np.asarray(centre, dtype=float)
    far = np.maximum(np.abs(np.asarray(lower, float) - c), np.abs(np.asarray(upper, float) - c))
    return float(np.sqrt(np.sum(w * far * far)))
