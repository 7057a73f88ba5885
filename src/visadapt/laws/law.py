"""The paper's laws, each written once: one compiled call from the measurement to the joint
reference acceleration (eqs. 20, 22-23, 26, 30-31, 37-39, robust mode).

:func:`kinematic_stage` is a :func:`visadapt._numerics.jit.kernel` (plain numpy, run as it
is by the ``"numpy"`` backend and compiled from this same source by the ``"numba"`` one).
It chains the image model (:mod:`visadapt.laws.image_model`, eqs. 5-10, 20), the joint
reference (:mod:`visadapt.laws.reference`, eqs. 22-23) and the kinematic adaptation
(:mod:`visadapt.laws.estimate_rates`, eqs. 30-31, 37-39). The
:class:`~visadapt.laws.controller.Controller` makes the Pinocchio calls around it and, for
the torque laws, calls :func:`~visadapt.laws.torque.dynamic_stage` (eqs. 28-29, 35-36).

Its arguments are records, not a list of values: the step's inputs, one output buffer, and
three constant records a controller builds once (:class:`StageLayout`): the arrays packed in
one float buffer (``CONST``), the integers in one int buffer (the layout table and the
kinematic constant's sparse pattern), and the scalar options in one float vector
(:class:`StageOptions`, read by name: ``options[ALPHA]``). Measured (Numba call overhead,
``python scripts/step_profile.py``): a float vector of options costs about half a
microsecond less per call than the options as positional values and several times less
than a NamedTuple or a structured record (which Numba types on every call).

Proof: this module only chains the modules above; each says what it keeps of Theorem 1.
"""

from __future__ import annotations

import math

import numpy as np

from .._numerics.absent import is_absent
from .._numerics.jit import compiled_as, kernel
from .._numerics.linalg import mv, unpack1, unpack2, unpack3
from ..adaptation.modifications import at_rest, gain_ramp
from ..regressors.kinematic import feature_kinematics
from ..regressors.slotine_li import polarised_velocities
from .estimate_rates import robust_kinematic_rates
from .gradient import kinematic_gradient
from .image_model import image_jacobian_rate, weight_rates, weights
from .noise_bias import noise_bias
from .reference import posture_acceleration, reference_acceleration
from .stage_records import (
    ALPHA,
    BIG_T,
    BZ0,
    BZ_ROW,
    DA,
    DAMPING_SIGMA,
    DDQ_R,
    DEAD_ZONE,
    DJA,
    DQ_R,
    EP,
    EP0,
    ERROR,
    EZ,
    EZ0,
    GAMMA_PERP,
    GAMMA_Z,
    GUARD_SIGMA,
    INDICES,
    INDPTR,
    JA,
    JACOBIAN,
    LEAK_PERP,
    LEAK_RATE,
    LEAK_Z,
    N_ENTRIES,
    NOISE_SIGMA,
    POSTURE,
    RAMP_EPS,
    RAMP_TAU,
    RATES,
    REST_DEAD_ZONE,
    ROBUST,
    SERVO_LEAD,
    SPLIT_GRAVITY,
    TORQUE,
    VALUES,
    VELOCITIES,
    WITH_POSTURE,
    Y_REF_PERP,
    Y_REF_Z,
    Z_HAT,
    A,
    S,
)


@kernel
def kinematic_stage(Kr, R_ee, optional, estimates, q, dq, x, dx, x_d, dx_d, ddx_d, t, out,
                    consts, ints, options):
    """Eqs. 20, 22, 26 and the kinematic adaptation, and for the torque laws eq. 23.

    Args:
        Kr, R_ee: the Pinocchio kinematic regressor and end-effector rotation of
            :func:`~visadapt.regressors.kinematic.feature_kinematics` (Kr absent: the
            feature kinematics A, JA, dJA, dA are in ``optional``, with the posture velocity
            nu and its rate (2, n), read when the options' posture flag is on;
            :class:`~.stage_records.StageLayout`).
        estimates: ``[a_d, a_z, a_perp]`` (p + m1 + m2,) (a_d absent, p = 0, for eq. 39).
        q: configuration (nq,) (only checked here); dq: joint velocity (n,) [rad/s].
        x, dx: image points [px] and velocities [px/s]; x_d, dx_d, ddx_d: the desired ones
            [px, px/s, px/s^2] (2N,). t: time since the start [s] (the gain ramp).
        out: written (:meth:`~.stage_records.StageLayout.outputs`): z_hat (N,) [m], J*^
            (2N, n), Delta x (2N,) [px], dq_r, ddq_r (torque laws and eq. 39's servo lead),
            s = dq - dq_r (n,), the kinematic part of the rates, the velocities (2, n) of the
            dynamic regressor calls.
        consts, ints, options: the controller's records (:class:`~.stage_records.StageLayout`,
            :class:`~.stage_records.StageOptions`).

    Returns:
        ``(sigma_min(J*^), lambda, bad)``: bad is :func:`first_non_finite` of the inputs (-1:
        all finite; otherwise nothing is computed and every output is NaN).
    """
    table = ints[:4 * N_ENTRIES].reshape((N_ENTRIES, 4))
    bad = first_non_finite(q, dq, x, dx, x_d, dx_d, ddx_d)
    if bad >= 0:  # nothing is computed from a non-finite input: every output NaN
        out[:] = math.nan
        return math.nan, 0.0, bad
    z_hat, J_out, error = unpack1(out, table, Z_HAT), unpack2(out, table, JACOBIAN), unpack1(out, table, ERROR)
    m1, m2 = table[GAMMA_Z, 1], table[GAMMA_PERP, 1]
    p = estimates.shape[0] - m1 - m2
    a_z, a_perp = estimates[p:p + m1], estimates[p + m1:]
    torque = options[TORQUE] != 0.0
    with_rate = torque or options[SERVO_LEAD] > 0.0  # eq. 23: the torque laws, eq. 39's lead
    A_, JA_, dJA, dA = features(Kr, R_ee, optional, consts, ints, table, dq, with_rate)
    Ez, bz_row, Ep = unpack2(consts, table, EZ), unpack1(consts, table, BZ_ROW), unpack3(consts, table, EP)
    cz, cp, bz = weights(Ez, unpack1(consts, table, EZ0), bz_row, options[BZ0], Ep,
                         unpack2(consts, table, EP0), a_z, a_perp)
    z_hat[:] = mv(A_, cz) + bz  # eq. 6
    gains = (unpack2(consts, table, GAMMA_Z), unpack2(consts, table, GAMMA_PERP))
    (err, mid, J, G, sigma, lam, slope, u_lam, v_lam, dx_r, y, dq_r, Y_star, Y_perp, da_z,
     da_perp) = kinematic_gradient(x, x_d, dx_d, dq, z_hat, A_, JA_, cz, cp, (Ez, bz_row, Ep),
                                   gains, optional, table, options)
    error[:] = err
    if options[NOISE_SIGMA] > 0.0:  # robust mode: the image noise's bias removed
        b_z, b_perp = noise_bias(options[NOISE_SIGMA], (da_z, da_perp), x, x_d, dx_d, dq, z_hat,
                                 A_, JA_, cz, cp, (Ez, bz_row, Ep), gains, optional, table, options)
        da_z -= b_z
        da_perp -= b_perp
    posture = options[WITH_POSTURE] != 0.0
    if options[ROBUST] != 0.0:
        leak = (unpack2(consts, table, LEAK_Z), unpack2(consts, table, LEAK_PERP), options[LEAK_RATE])
        zone = options[REST_DEAD_ZONE] if at_rest(dx_d, ddx_d) else options[DEAD_ZONE]
        da_z, da_perp = robust_kinematic_rates(
            (da_z, da_perp), (Y_star, Y_perp), error, gain_ramp(t, options[RAMP_TAU], options[RAMP_EPS]),
            (a_z, a_perp), leak, (options[Y_REF_Z], options[Y_REF_PERP], zone, options[GUARD_SIGMA],
                                  options[DAMPING_SIGMA]), (sigma, u_lam, v_lam), (JA_, Ez, bz_row, Ep, mid))
    J_out[:] = J
    unpack1(out, table, DQ_R)[:] = dq_r
    unpack1(out, table, S)[:] = dq - dq_r
    rates = unpack1(out, table, RATES)
    rates[p:p + m1] = da_z
    rates[p + m1:] = da_perp
    if with_rate:  # eq. 23 with the running estimate rates
        dcz, dcp, dbz = weight_rates(Ez, bz_row, Ep, da_z, da_perp)
        dJ = image_jacobian_rate(JA_, dJA, cz, cp, dcz, dcp, mid, 0.5 * (dx + dx_d))
        dz_hat = mv(dA, cz) + mv(A_, dcz) + dbz
        ddx_r = ddx_d - options[ALPHA] * (dx - dx_d)
        ddq_r = reference_acceleration(J, G, y, dq_r, z_hat, dz_hat, dx_r, ddx_r, dJ, lam, slope, u_lam, v_lam)
        if posture:
            ddq_r = ddq_r + posture_acceleration(J, G, unpack2(optional, table, POSTURE)[1])
        unpack1(out, table, DDQ_R)[:] = ddq_r
    if torque:
        polarised_velocities(dq, dq_r, options[SPLIT_GRAVITY] != 0.0, unpack2(out, table, VELOCITIES))
    return sigma, lam, bad


@kernel
def features(Kr, R_ee, optional, consts, ints, table, dq, with_rate):
    """The feature kinematics ``(A, JA, dJA, dA)`` (:mod:`visadapt.laws.image_model`'s
    layout): from the Pinocchio kinematic regressor Kr (the fused route,
    :func:`~visadapt.regressors.kinematic.feature_kinematics`, along dq [rad/s] with their
    rates when ``with_rate``), or, Kr absent (:mod:`visadapt._numerics.absent`), as the caller
    computed them (``optional``)."""
    if not is_absent(Kr):
        return feature_kinematics(
            Kr, R_ee, unpack2(consts, table, BIG_T), unpack1(ints, table, INDPTR),
            unpack1(ints, table, INDICES), unpack1(consts, table, VALUES), table[Z_HAT, 1],
            dq.shape[0], dq, with_rate)
    return (unpack2(optional, table, A), unpack3(optional, table, JA),
            unpack3(optional, table, DJA), unpack2(optional, table, DA))


@kernel
def first_non_finite(q, dq, x, dx, x_d, dx_d, ddx_d):
    """Index (0-6) of the first of the step's inputs holding a NaN or an infinity, or -1."""
    if np.isfinite(np.concatenate((q, dq, x, dx, x_d, dx_d, ddx_d))).all():  # one check, not seven
        return -1
    for i, arr in enumerate((q, dq, x, dx, x_d, dx_d, ddx_d)):
        if not np.isfinite(arr).all():
            return i
    return -1


@compiled_as(first_non_finite)
def _first_non_finite_loops(q, dq, x, dx, x_d, dx_d, ddx_d):  # no temporary arrays
    for i, arr in enumerate((q, dq, x, dx, x_d, dx_d, ddx_d)):
        for value in arr:
            if not math.isfinite(value):
                return i
    return -1
