"""When a run has converged: one mark per feature point, for any number of points.

A run records the stacked image error ``e = x - x_d`` of its N feature points, a 2N-vector
[px]. Its norm grows with N for the same error at every point: if each point is off by ``r``
px, ``|e| = sqrt(N) r``. A mark on the stacked norm therefore asks ``1 / sqrt(N)`` of what it
asks of one point (0.5 px per corner of a four-corner marker for a 1 px mark). The mark here
is on the RMS error per feature point,

    rms_per_point = RMS_t(|e(t)|) / sqrt(N)        [px],  over the last 5 s,

which is the RMS over time and points of the points' own error norms
(``|e|^2 = sum_i |e_i|^2``, so ``RMS_t |e| / sqrt(N) = sqrt(mean_{t,i} |e_i|^2)``), and
equals the stacked RMS for one point. A run has converged when

    rms_per_point <= max(CONVERGED_PX_PER_POINT, 3 sigma)      (sigma: pixel noise [px]),

1 px per point, or three standard deviations of the measurement noise per coordinate where
that is more (the true image follows the measured one, so a well-converged loop keeps an
error of the noise's order; 3 sigma covers it). Equivalently: the stacked RMS below
``sqrt(N) max(1 px, 3 sigma)`` (:func:`stacked_limit_px`). Of the two marks the project used
(``1 px + 3 sigma`` on the stacked error for a run's status, ``max(1 px, 3 sigma)`` per point
for the envelope's maps), this is the stricter one: the maps keep the meaning they were
measured with, and a noisy run's status asks no less than before.

This is a judgement of a finished run, not a part of any law: it changes nothing in the
closed loop or in Theorem 1 (V-dot <= 0 holds or not regardless of how the run is graded).
The run's status (:meth:`visadapt.runtime.result.SimulationResult.outcome`), the sweep's
``converged`` column and the envelope's ``success`` all use :func:`converged`.
"""

from __future__ import annotations

import math

from ..errors import InputError

__all__ = ["CONVERGED_PX_PER_POINT", "per_point_rms", "convergence_limit_px",
           "stacked_limit_px", "converged"]

#: RMS image error per feature point over the last 5 s [px] at or below which (plus 3 x the
#: pixel noise) a run has converged.
CONVERGED_PX_PER_POINT = 1.0


def _points(n_points) -> int:
    n = int(n_points)
    if n < 1:
        raise InputError(f"the number of feature points must be >= 1, got {n_points!r}")
    return n


def per_point_rms(stacked_rms_px, n_points: int) -> float | None:
    """The RMS error per feature point [px]: the stacked 2N-vector's RMS [px] over sqrt(N)
    (None when the stacked RMS is None: no finite error recorded). One point: unchanged."""
    if stacked_rms_px is None:
        return None
    n = _points(n_points)
    return float(stacked_rms_px) if n == 1 else float(stacked_rms_px) / math.sqrt(n)


def convergence_limit_px(noise_px: float = 0.0) -> float:
    """The per-point mark [px]: ``max(CONVERGED_PX_PER_POINT, 3 x noise_px)`` (noise:
    standard deviation per pixel coordinate [px])."""
    return max(CONVERGED_PX_PER_POINT, 3.0 * float(noise_px or 0.0))


def stacked_limit_px(n_points: int, noise_px: float = 0.0) -> float:
    """The same mark on the stacked error's RMS [px]: ``sqrt(N) x`` :func:`convergence_limit_px`."""
    return math.sqrt(_points(n_points)) * convergence_limit_px(noise_px)


def converged(stacked_rms_px, n_points: int, noise_px: float = 0.0) -> bool:
    """True when the per-point RMS of a stacked RMS [px] over N points is at or below the mark
    (:func:`convergence_limit_px`); False for None or NaN (nothing finite to judge)."""
    rms = per_point_rms(stacked_rms_px, n_points)
    return rms is not None and math.isfinite(rms) and rms <= convergence_limit_px(noise_px)
