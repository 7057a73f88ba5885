"""The adaptation laws' rate modifications of robust mode, as kernels, and what each does to
Theorem 1's argument (derivations and the measurements behind them: ``docs/robust.md``).

Each changes the estimates' rates ``da/dt`` only, never the reference or the feedback:

* :func:`gain_ramp`: ``Gamma(t) = Gamma (eps + (1 - eps)(1 - exp(-t/tau)))``. Growing gains
  keep the Lyapunov argument (the extra term ``1/2 Da^T d/dt(Gamma^-1) Da`` is <= 0).
* :func:`normalisation`: the kinematic rates divided by ``1 + |Y|_F^2 / Y_ref^2``. The V2
  cross terms then cancel only up to the factor: outside the proof, chosen by measurement.
* :func:`dead_zone_factor`: the kinematic laws' adaptation stops while ``|Delta x|`` is
  inside the zone. The classic dead-zone argument: outside it V decreases; inside, the
  estimates stay bounded and the error converges to a residual set of the zone's size.
  :func:`at_rest` says when the wider zone of a held set-point applies (the reference at rest:
  the regressor's only excitation is then the error itself).

Leakage (switching-sigma, zero inside the parameter set's radius) is :mod:`.leakage`.

Which are on, and their values: :class:`visadapt.laws.Robustness`.
"""

from __future__ import annotations

import math

import numpy as np

from .._numerics.jit import kernel
from .._numerics.linalg import dot


@kernel
def normalisation(Y: np.ndarray, y_ref: float) -> float:
    """Normalised-gradient factor ``1 / (1 + |Y|_F^2 / y_ref^2)`` (1 when ``y_ref <= 0``).

    With Gamma scaled so that the adaptation mode sits at sqrt(kappa) alpha for
    ``|Y| = y_ref``, this caps it there for any image speed."""
    if y_ref <= 0.0:
        return 1.0
    flat = Y.ravel()
    return 1.0 / (1.0 + dot(flat, flat) / (y_ref * y_ref))


@kernel
def dead_zone_factor(error_norm: float, width: float) -> float:
    """0 while ``|Delta x| <= width`` [px], rising smoothly (C^1) to 1 at twice it; 1 if off.

    It gates the kinematic laws, whose error signal is Delta x. The dynamic law (eq. 29)
    is driven by s, not Delta x: gating it on |Delta x| was measured to destabilise the
    inverse-Jacobian-like law under noise (aborts at 2.6-9.7 s), so it is left ungated."""
    if width <= 0.0:
        return 1.0
    u = min(max(error_norm / width - 1.0, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


@kernel
def at_rest(dx_d: np.ndarray, ddx_d: np.ndarray) -> bool:
    """Whether the desired image is at rest: every entry of ``dx_d`` [px/s] and ``ddx_d``
    [px/s^2] exactly 0 (a held set-point, after its blend). Then ``dx_r = -alpha Delta x``
    and the kinematic regressors carry no excitation of their own: inside the noise band the
    adaptation could only learn the noise (``docs/robust.md``, "Noise dead zone")."""
    for i in range(dx_d.shape[0]):
        if dx_d[i] != 0.0 or ddx_d[i] != 0.0:
            return False
    return True


@kernel
def rest_gain(Y: np.ndarray, k: np.ndarray, gamma: np.ndarray, alpha: float, g_out: np.ndarray) -> None:
    """The rest gain's factors ``g_i = min(1, alpha / (gamma_i p_row max_j Y_ji^2 / k_j))`` into
    ``g_out`` (p,): Y the gravity regressor (n, p) at the measured q, k the diagonal of K (n,)
    [N m s/rad], gamma the diagonal of Gamma_d (p,), alpha the image gain [1/s], p_row the most
    nonzero entries of a row of Y. Then every ``(Y diag(g gamma) Y^T)_jj <= alpha k_j``
    (:mod:`.rest_gravity`)."""
    n, p = Y.shape
    p_row = 1
    for j in range(n):
        count = 0
        for i in range(p):
            if Y[j, i] != 0.0:
                count += 1
        p_row = max(p_row, count)
    for i in range(p):
        top = 0.0
        for j in range(n):
            top = max(top, Y[j, i] * Y[j, i] / k[j])
        stiffness = gamma[i] * p_row * top  # [1/s]
        g_out[i] = 1.0 if stiffness <= alpha else alpha / stiffness


@kernel
def gain_ramp(t: float, tau: float, eps: float) -> float:
    """Adaptation-gain factor ``eps + (1 - eps)(1 - exp(-t / tau))`` at time t [s] since the
    start (1 when ``tau <= 0``: off)."""
    if tau <= 0.0:
        return 1.0
    return eps + (1.0 - eps) * (1.0 - math.exp(-max(t, 0.0) / tau))
