"""The paper's kinematic adaptation gradient as a function of the image point: eqs. 20, 22,
26 and 30-31 (xi = dq_r), 37-38 (xi = dq), 39, written once.

:func:`kinematic_gradient` is what :func:`visadapt.laws.law.kinematic_stage` evaluates at
the measured point, and what :func:`visadapt.laws.noise_bias.noise_bias` evaluates again at
the sigma points around it (the rate's dependence on the image noise). Kernels as in
:mod:`visadapt.laws.image_model`.

Proof: the paper's expressions, unchanged; robust mode's damped inverse and null-space
velocity enter as in :mod:`visadapt.laws.reference`.
"""

from __future__ import annotations

from .._numerics.jit import kernel
from .._numerics.linalg import unpack2
from .estimate_rates import kinematic_rates
from .image_model import image_jacobian, kinematic_regressors
from .reference import gram_inverse, reference_velocity, with_posture
from .robust import least_squares_gram
from .stage_records import (
    ALPHA,
    DAMPING_SIGMA,
    LAM_MAX,
    LS_DAMPING,
    LS_RCOND,
    POSTURE,
    RCOND,
    WITH_POSTURE,
    WITH_REFERENCE,
)


@kernel
def kinematic_gradient(x, x_d, dx_d, dq, z_hat, A_, JA_, cz, cp, model, gains, optional, table,
                       options):
    """The image model, eq. 22's reference and the paper's kinematic rates at image point x.

    Args:
        x, x_d, dx_d: the image point the law steps on, the desired point and velocity
            (2N,) [px, px, px/s]; dq: joint velocity (n,) [rad/s] (xi of eqs. 37-38).
        z_hat: the estimated depths (N,) [m] (eq. 6: independent of x).
        A_, JA_: the feature kinematics; cz, cp: the image model's weights
            (:mod:`visadapt.laws.image_model`); model: ``(Ez, bz_row, Ep)``.
        gains: ``(Gamma_z, Gamma_perp)``.
        optional, table, options: the stage's records (the null-space velocity nu, the
            options by name: :mod:`visadapt.laws.stage_records`).

    Returns:
        ``(error, mid, J, G, sigma, lam, slope, u, v, dx_r, y, dq_r, Y_star, Y_perp, da_z,
        da_perp)``: Delta x, (x + x_d)/2, J*^ (eq. 20; least squares: its kept part), eq. 22's
        inverse and its smallest (or top) singular pair, the reference, the regressors (eq.
        26, 10) and the paper's rates (eqs. 30-31, 37-39).
    """
    Ez, bz_row, Ep = model
    error = x - x_d  # Delta x
    mid = 0.5 * (x + x_d)
    J = image_jacobian(JA_, cz, cp, mid)  # eq. 20
    if options[LS_DAMPING] > 0.0:  # the least-squares reference (2N above the rank of J*^)
        J, G, sigma, lam, slope, u, v = least_squares_gram(J, options[LS_DAMPING], options[LS_RCOND])
    else:
        G, sigma, lam, slope, u, v = gram_inverse(J, options[DAMPING_SIGMA], options[LAM_MAX],
                                                  options[RCOND])
    dx_r, y, dq_r = reference_velocity(J, G, z_hat, dx_d, error, options[ALPHA])  # eq. 22
    if options[WITH_POSTURE] != 0.0:
        y, dq_r = with_posture(J, G, y, unpack2(optional, table, POSTURE)[0])
    xi = dq_r if options[WITH_REFERENCE] != 0.0 else dq
    Y_star, Y_perp = kinematic_regressors(A_, JA_, Ez, bz_row, Ep, xi, dx_r, mid)  # eq. 26
    da_z, da_perp = kinematic_rates(Y_star, Y_perp, error, gains[0], gains[1])
    return (error, mid, J, G, sigma, lam, slope, u, v, dx_r, y, dq_r, Y_star, Y_perp, da_z,
            da_perp)
