"""The kinematic estimates' adaptation: eqs. 30-31 (inverse-Jacobian-like law), 37-38
(transpose-Jacobian law), 39 (kinematic law), and robust mode's measures on it.

One step, one function: :func:`kinematic_rates` is the paper's gradient law,
:func:`robust_kinematic_rates` applies robust mode's modifications to its output (the
place where a further modification of the rates goes). Kernels as in
:mod:`visadapt.laws.image_model`.

Proof: the paper's rates make the cross term of V2-dot vanish (Theorem 1, step 2); each
modification's effect on that step is listed in :mod:`visadapt.laws.robust`.
"""

from __future__ import annotations

import math

from .._numerics.jit import kernel

# mv/vm/mm: hand loops when compiled (Numba's @ measured ~15 % slower per Panda step)
from .._numerics.linalg import dot, mv, vm
from ..adaptation.leakage import add_switching_leak
from ..adaptation.modifications import dead_zone_factor, normalisation
from .image_model import image_jacobian, weight_rates
from .robust import guard_factor


@kernel
def kinematic_rates(Y_star, Y_perp, error, Gamma_z, Gamma_perp):
    """``(da_z, da_perp)``, eqs. 30-31 (xi = dq_r), 37-38 (xi = dq) and 39:

    .. math::
        \\dot{\\hat a}_z = -\\Gamma_z Y_z^{*T} \\Delta x,\\qquad
        \\dot{\\hat a}_z^\\perp = \\Gamma_z^\\perp Y_z^{\\perp T} \\Delta x
    """
    da_z = -mv(Gamma_z, vm(error, Y_star))  # eqs. 30, 37, 39: -Gamma_z Y_z*^T Delta x
    da_perp = mv(Gamma_perp, vm(error, Y_perp))  # eqs. 31, 38: Gamma_perp Y_perp^T Delta x
    return da_z, da_perp


@kernel
def robust_kinematic_rates(rates, regressors, error, ramp, estimates, leak, measures,
                           smallest, model):
    """Robust mode on the kinematic rates (:mod:`visadapt.laws.robust`), in order: gain ramp
    x dead zone, normalised gradient, switching-sigma leakage, rank guard.

    Args:
        rates: ``(da_z, da_perp)`` of :func:`kinematic_rates` (updated in place).
        regressors: ``(Y_z*, Y_perp)``; error: Delta x (2N,) [px].
        ramp: the gain ramp's factor in [eps, 1].
        estimates: ``(a_z, a_perp)`` now.
        leak: ``(set_z (2, m1), set_perp (2, m2), sigma0 [1/s])``: the switching-sigma
            leakage's sets, centre and half-widths (:func:`~visadapt.adaptation.leakage.
            add_switching_leak`; sigma0 0: off).
        measures: ``(y_ref_z, y_ref_perp, dead_zone [px], guard_sigma, damping_sigma
            [px m/rad])`` (0: that measure off).
        smallest: ``(sigma_min(J*^), u_min, v_min)``, its singular pair.
        model: ``(JA, Ez, bz_row, Ep, mid)`` of :mod:`visadapt.laws.image_model` (the rank
            guard's d sigma / dt).

    Returns:
        ``(da_z, da_perp)``.
    """
    da_z, da_perp = rates
    Y_star, Y_perp = regressors
    y_ref_z, y_ref_perp, dead_zone, guard_sigma, damping_sigma = measures
    set_z, set_perp, sigma0 = leak
    sigma, u_min, v_min = smallest
    f = ramp * dead_zone_factor(math.sqrt(dot(error, error)), dead_zone)
    da_z *= f * normalisation(Y_star, y_ref_z)
    add_switching_leak(da_z, estimates[0], set_z, sigma0)
    da_perp *= f * normalisation(Y_perp, y_ref_perp)
    add_switching_leak(da_perp, estimates[1], set_perp, sigma0)
    if guard_sigma > 0.0 and sigma < guard_sigma:  # d sigma / dt due to the rates alone
        JA, Ez, bz_row, Ep, mid = model
        dcz, dcp, _ = weight_rates(Ez, bz_row, Ep, da_z, da_perp)
        dsigma = dot(u_min, mv(image_jacobian(JA, dcz, dcp, mid), v_min))
        g = guard_factor(sigma, dsigma, guard_sigma, 0.5 * min(damping_sigma, guard_sigma))
        da_z *= g
        da_perp *= g
    return da_z, da_perp
