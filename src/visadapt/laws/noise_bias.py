"""Image noise without drift: the errors-in-variables correction of the kinematic rates.

The law steps on a measured point ``x_m = x + n``, n the image noise (zero mean, variance
sigma^2 per coordinate, independent between coordinates; sigma as the loop's image observer
estimates it, :attr:`visadapt.runtime.prediction.Observer.noise_px`). The kinematic rates
``R(x) = (da_z, da_perp)`` of eqs. 30-31, 37-38, 39 are not linear in x: ``Delta x``,
``dx_r = dx_d - alpha Delta x``, ``(x + x_d)/2`` and, through J*^+, ``dq_r`` all move with n,
and products of them carry the noise's variance. Expanding,

    E[R(x + n)] = R(x) + (sigma^2 / 2) Laplacian_x R(x) + O(sigma^4),

so the rate is biased by ``b = (sigma^2 / 2) Laplacian_x R``. Its main part is the term
``-alpha Delta x^T Delta x`` inside ``Y_z*^T Delta x`` (eq. 26's ``dx_r Y_z``), whose mean is
``-alpha (|e|^2 + 2 sigma^2)`` per point: it pushes the depth estimates up at a constant
rate however small the true error e, until J*^ loses rank. With ``xi`` independent of x (eqs.
37-38: xi = dq) the rate is quadratic in n and

    b_z = -Gamma_z sigma^2 sum_k (-2 alpha Y_depth,k + Y_rate,k(xi)),   b_perp = 0

exactly (Y_depth,k = dz_k/da_z, Y_rate,k(xi) = d(J_z,k xi)/da_z: eqs. 6-7); with xi = dq_r
(eqs. 30-31, 39) the reference's dependence on x adds terms of the same order, which
:func:`noise_bias` includes: it evaluates the law's own gradient at the sigma points
``x +- sigma e_i`` (one per image coordinate),

    b = 1/2 sum_i [R(x + sigma e_i) + R(x - sigma e_i) - 2 R(x)] = (sigma^2/2) Laplacian R + O(sigma^4)

(exact for the quadratic case). The corrected rate ``R(x_m) - b(x_m)`` has mean
``R(x) + O(sigma^4)``: the gradient the noise-free measurement would give, on average.

Proof (Theorem 1, step 2): with sigma = 0 nothing changes. With noise the published rates
are not the noise-free ones in the mean; the correction removes that mean to O(sigma^4), so
V2's cross terms cancel in expectation (to that order) instead of leaving the constant
drift ``-Gamma_z b``. What remains is the zero-mean part of the noise, as for any gradient
law with measurement noise: V2-dot <= 0 holds in expectation up to O(sigma^4), not
instant by instant. The noise is taken as independent of the state at the instant (the
closed loop correlates the true error with past noise over about 1/alpha; this is outside
the formula). Measured: ``docs/robust.md``.
"""

from __future__ import annotations

import numpy as np

from .._numerics.jit import kernel
from .gradient import kinematic_gradient


@kernel
def noise_bias(sigma, rates, x, x_d, dx_d, dq, z_hat, A_, JA_, cz, cp, model, gains, optional,
               table, options):
    """``(b_z, b_perp)``: the noise bias of the kinematic rates at image noise ``sigma``
    [px per coordinate] (module docstring), by the sigma points ``x +- sigma e_i``.

    Args:
        sigma: the noise of x [px per coordinate] (<= 0: no bias, zeros).
        rates: ``(da_z, da_perp)`` of :func:`~visadapt.laws.gradient.kinematic_gradient` at x.
        the rest: :func:`~visadapt.laws.gradient.kinematic_gradient`'s arguments.

    Returns:
        ``(b_z (m1,), b_perp (m2,))`` in the units of the rates; subtract them.
    """
    da_z, da_perp = rates
    b_z, b_perp = np.zeros(da_z.shape[0]), np.zeros(da_perp.shape[0])
    if not sigma > 0.0:
        return b_z, b_perp
    shifted = x.copy()
    for i in range(x.shape[0]):
        for h in (sigma, -sigma):
            shifted[i] = x[i] + h
            g = kinematic_gradient(shifted, x_d, dx_d, dq, z_hat, A_, JA_, cz, cp, model, gains,
                                   optional, table, options)
            b_z += 0.5 * (g[14] - da_z)
            b_perp += 0.5 * (g[15] - da_perp)
        shifted[i] = x[i]
    return b_z, b_perp
