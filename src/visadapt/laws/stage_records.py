"""The arguments of the compiled law, as records: what :func:`visadapt.laws.law.kinematic_stage`
reads, by name.

A compiled call pays for every argument it is given (Numba types and unboxes each one): 46
positional values cost about 0.6 us, a NamedTuple or a structured record of the same values
1.75-3 us (typed on every call), one float vector about 0.3 us. So the scalar options travel
as one float vector whose entries are named by :class:`StageOptions` (entry ``i`` is field
``i``; the upper-case indices below are the names the kernel reads them by), and the arrays
as one float buffer, one int buffer and one output buffer, laid out by one table
(:class:`StageLayout`; :func:`visadapt._numerics.linalg.pack`). Bookkeeping of the call:
nothing here touches the law or the proof.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._numerics.linalg import pack
from .robust import LAMBDA_AT_ZERO, RANK_RCOND

__all__ = ["StageOptions", "StageLayout"]


class StageOptions(NamedTuple):
    """The scalar options of :func:`kinematic_stage` (one float vector on the compiled side:
    :meth:`array`; entry ``i`` is field ``i``, named by the module's upper-case indices).

    Attributes:
        alpha: image error gain [1/s] (eq. 22).
        with_reference: the kinematic regressors use dq_r (eqs. 30-31, 39), else dq (37-38).
        torque: compute eq. 23 and the dynamic regressors' velocities (torque laws).
        robust: robust mode's measures on the rates (:mod:`visadapt.laws.robust`).
        ramp_tau [s], ramp_eps: the gain ramp.
        damping_sigma [px m/rad], lam_max [px m/rad]: the damped inverse (0: off).
        guard_sigma [px m/rad]: the rank guard (0: off).
        y_ref_z, y_ref_perp: the normalised gradient's references (0: off).
        leak_rate [1/s]: sigma0 of the switching-sigma leakage (0: off); dead_zone [px]:
            the kinematic adaptation's dead zone (0: off); rest_dead_zone [px]: the zone
            while the reference rests (dx_d = 0: a held set-point).
        ls_rcond, ls_damping: the least-squares reference (``ls_damping`` 0: eq. 22's).
        rcond: Gram-matrix conditioning below which the SVD is used.
        split_gravity: the dynamic regressor's form (the velocities of its calls).
        bz0: the constant of the depth model (:class:`~visadapt.regressors.image.LawImageConstants`).
        with_posture: a null-space velocity is on (the posture option, the joint-limit term:
            its velocity and rate are the optional input ``POSTURE`` (2, n)).
        noise_sigma: the image noise [px per coordinate] whose bias is removed from the
            kinematic rates (:mod:`visadapt.laws.noise_bias`; 0: off).
        servo_lead: the velocity servo's declared time constant T [s] whose lag eq. 39's
            command leads (:mod:`visadapt.laws.kinematic`): eq. 23 is computed for it (0: off).
    """

    alpha: float
    with_reference: bool
    torque: bool
    robust: bool
    ramp_tau: float
    ramp_eps: float
    damping_sigma: float
    lam_max: float
    guard_sigma: float
    y_ref_z: float
    y_ref_perp: float
    leak_rate: float
    ls_rcond: float
    ls_damping: float
    dead_zone: float
    rcond: float
    split_gravity: bool
    bz0: float
    with_posture: bool
    noise_sigma: float = 0.0
    servo_lead: float = 0.0
    rest_dead_zone: float = 0.0

    def array(self) -> np.ndarray:
        """The options as the float vector :func:`kinematic_stage` reads."""
        return np.array(self, dtype=float)


(ALPHA, WITH_REFERENCE, TORQUE, ROBUST, RAMP_TAU, RAMP_EPS, DAMPING_SIGMA, LAM_MAX, GUARD_SIGMA,
 Y_REF_Z, Y_REF_PERP, LEAK_RATE, LS_RCOND, LS_DAMPING, DEAD_ZONE, RCOND, SPLIT_GRAVITY,
 BZ0, WITH_POSTURE, NOISE_SIGMA, SERVO_LEAD, REST_DEAD_ZONE) = range(22)

#: entries of the layout table: the constant arrays (float buffer), the sparse pattern (int
#: buffer), the outputs (output buffer) and the optional inputs (optional buffer)
(BIG_T, VALUES, EZ, EZ0, BZ_ROW, EP, EP0, LEAK_Z, LEAK_PERP, GAMMA_Z, GAMMA_PERP,
 INDPTR, INDICES,
 Z_HAT, JACOBIAN, ERROR, DQ_R, DDQ_R, S, RATES, VELOCITIES,
 A, JA, DJA, DA, POSTURE) = range(26)
N_ENTRIES = 26
OUTPUTS = (Z_HAT, JACOBIAN, ERROR, DQ_R, DDQ_R, S, RATES, VELOCITIES)
#: dimensions of the output and optional entries
NDIM = {Z_HAT: 1, JACOBIAN: 2, ERROR: 1, DQ_R: 1, DDQ_R: 1, S: 1, RATES: 1, VELOCITIES: 2,
        A: 2, JA: 3, DJA: 3, DA: 2, POSTURE: 2}


def _table(shapes: dict, first: int) -> tuple[np.ndarray, int]:
    """Rows ``first ..`` of the layout table for arrays of ``shapes`` (entry -> shape) laid
    one after the other, and the total size."""
    rows, offset = np.zeros((len(shapes), 4), dtype=np.int64), 0
    for i, (entry, shape) in enumerate(sorted(shapes.items())):
        assert entry == first + i
        rows[i, 0] = offset
        rows[i, 1:1 + len(shape)] = shape
        offset += int(np.prod(shape))
    return rows, offset


class StageLayout:
    """The constant records of one controller's :func:`kinematic_stage`, and the views of
    its output and optional buffers.

    Args:
        arrays: the constant arrays in entry order ``BIG_T .. GAMMA_PERP`` (the kinematic
            constant's BigT and values, the image model's Ez, ez0, bz_row, Ep, ep0, the
            leakage's sets of a_z and a_perp (2, m): centre, half-widths, the gains Gamma_z,
            Gamma_perp).
        indptr, indices: the kinematic constant's sparse pattern.
        outputs: the shapes of the outputs in entry order ``Z_HAT .. VELOCITIES``.
        optional: the shapes of the optional inputs ``A .. POSTURE`` (all zero-sized: none).
    """

    def __init__(self, arrays, indptr, indices, outputs, optional):
        self.consts, float_rows = pack(*arrays)
        out_rows, self.out_size = _table(dict(zip(OUTPUTS, outputs, strict=True)), Z_HAT)
        opt_rows, self.optional_size = _table(dict(zip((A, JA, DJA, DA, POSTURE), optional,
                                                       strict=True)), A)
        head = 4 * N_ENTRIES
        int_rows = np.array([[head, len(indptr), 0, 0], [head + len(indptr), len(indices), 0, 0]],
                            dtype=np.int64)
        table = np.vstack([float_rows, int_rows, out_rows, opt_rows])
        assert table.shape == (N_ENTRIES, 4)
        self.ints = np.concatenate([table.ravel(), np.asarray(indptr, np.int64),
                                    np.asarray(indices, np.int64)])
        self.table = table
        #: the outputs' slices of the output buffer (entry order ``Z_HAT .. VELOCITIES``) and
        #: the shapes of its two matrices, J*^ and the velocities: the step's views, built once
        self.slices = tuple(slice(a, b) for a, b, _ in (self._view(e) for e in OUTPUTS))
        self.shape_J, self.shape_velocities = self._view(JACOBIAN)[2], self._view(VELOCITIES)[2]
        self._optional = {e: self._view(e) for e in (A, JA, DJA, DA, POSTURE)}

    def _view(self, entry: int):
        """``(start, stop, shape)`` of an entry in its buffer."""
        o, *dims = (int(d) for d in self.table[entry])
        shape = tuple(dims[:NDIM[entry]])
        return o, o + int(np.prod(shape)), shape

    def outputs(self, out: np.ndarray) -> list:
        """The output arrays of ``out`` (views): z_hat, J*^, Delta x, dq_r, ddq_r, s, rates,
        velocities."""
        z_hat, J, error, dq_r, ddq_r, s, rates, velocities = (out[sl] for sl in self.slices)
        return [z_hat, J.reshape(self.shape_J), error, dq_r, ddq_r, s, rates,
                velocities.reshape(self.shape_velocities)]

    def optional(self, buffer: np.ndarray, entry: int) -> np.ndarray:
        """The view of optional input ``entry`` (``A .. POSTURE``) of ``buffer``."""
        a, b, shape = self._optional[entry]
        return buffer[a:b].reshape(shape)


def stage_options(controller, state) -> StageOptions:
    """The options of ``controller``'s :func:`~visadapt.laws.law.kinematic_stage` in
    ``state`` (a :class:`~visadapt.laws.state.ControllerState`): its law, gains and robust
    mode, with the damping and rank-guard thresholds fixed at the start and the dead zone
    the observer's noise level sets (:meth:`~visadapt.laws.controller.Controller.dead_zone`).
    Paper mode (or before the start): every measure off."""
    rb, gm = controller.robust, controller.gain_matrices
    if rb is None or state.thresholds is None:
        robust, damp, lam_max, guard, y_z, y_p = False, 0.0, 0.0, 0.0, 0.0, 0.0
        ramp, leak = (0.0, 1.0), 0.0
    else:
        damp, guard = state.thresholds
        robust, lam_max, leak = True, LAMBDA_AT_ZERO * damp, controller.leak_rate
        y_z, y_p = float(rb.y_ref_z or 0.0), float(rb.y_ref_perp or 0.0)
        ramp = (float(rb.ramp_tau or 0.0), float(rb.ramp_eps))
    ls = (RANK_RCOND, rb.ls_damping) if controller.least_squares else (0.0, 0.0)
    return StageOptions(
        alpha=float(gm.alpha), with_reference=controller.adapts_with_reference,
        torque=controller.uses_dynamics, robust=robust, ramp_tau=ramp[0], ramp_eps=ramp[1],
        damping_sigma=float(damp), lam_max=float(lam_max), guard_sigma=float(guard),
        y_ref_z=y_z, y_ref_perp=y_p, leak_rate=leak, ls_rcond=ls[0], ls_damping=ls[1],
        dead_zone=controller.dead_zone(state), rest_dead_zone=controller.dead_zone(state, at_rest=True),
        rcond=1e-6,
        split_gravity=controller._split_gravity, bz0=float(controller._ic[3]),
        with_posture=controller.null_space.active,
        noise_sigma=float(state.noise_px or 0.0) if robust and rb.noise_bias else 0.0,
        servo_lead=float(controller.servo_time_constant))
