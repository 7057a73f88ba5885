"""One evaluation of a law on trusted inputs: the Pinocchio calls and the compiled stages of
:meth:`visadapt.laws.controller.Controller.step` and ``step_unchecked``.

The order of a step: the feature kinematics' Pinocchio call, the null-space velocity nu
when a joint is in its limit band, :func:`~visadapt.laws.law.kinematic_stage` (eqs. 20,
22-23, 26, 30-31, 37-39) into one output buffer, then, for the torque laws, the torque
regressors' Pinocchio calls and :func:`~visadapt.laws.torque.dynamic_stage` (eqs. 28-29,
35-36). It runs every control period, so it keeps to plain local names and builds only the
step's own arrays: one output buffer and its views (the :class:`~.step_result.StepResult`
holds them), the torque. Bookkeeping of the calls: the arithmetic is the kernels', and
nothing here touches the proof.
"""

from __future__ import annotations

import numpy as np

from ..errors import NonFiniteInput, NotStarted, RankDeficientJacobian
from .stage_records import DA, DJA, JA, POSTURE
from .stage_records import A as FEATURES_A
from .step_result import StepResult

#: the step's inputs, in the order the kernel's ``bad`` index names them
INPUTS = ("q", "dq", "x", "dx", "x_d", "dx_d", "ddx_d")


def _generic_features(ctrl, layout, q, dq) -> np.ndarray:
    """The optional buffer with the feature kinematics (A, JA, dJA, dA) of a robot whose
    kinematics are not a plain serial chain (computed in Python, not by the kernel)."""
    optional = np.empty(layout.optional_size)
    for entry, arr in zip((FEATURES_A, JA, DJA, DA),
                          ctrl.image.kin.fused(q, dq if ctrl._reference_rate else None), strict=True):
        layout.optional(optional, entry)[...] = arr
    return optional


def evaluate(ctrl, state, t, q, dq, x, dx, x_d, dx_d, ddx_d, check: bool = False) -> StepResult:
    """The law on trusted inputs (C-contiguous float arrays of the right shapes). The first
    kernel checks finiteness anyway: a non-finite input computes nothing and gives NaN
    outputs, or, with ``check``, raises :class:`NonFiniteInput` naming it.

    Raises:
        NotStarted: robust mode before the start; RankDeficientJacobian: strict mode.
    """
    if not state.started:
        raise NotStarted(ctrl.name)
    th, rl, nz = ctrl._options_key  # (the memo of Controller._options, inline)
    if state.thresholds is th and state.rank_loss is rl and state.noise_px is nz:
        ks_options, ds_consts, resting = ctrl._options_value
    else:
        ks_options, ds_consts, resting = ctrl._options(state)
    layout = ctrl._layout
    if ctrl._kinematics is None:  # the generic route: kinematics computed here
        Kr, R_ee = ctrl._no_raw
        optional = _generic_features(ctrl, layout, q, dq)
    else:
        Kr, R_ee = ctrl.image.kin.raw(q)
        optional = ctrl._no_optional
    null_space = ctrl.null_space
    if null_space.active and null_space.acting(q):  # nu and its rate, POSTURE (joint_limits.py)
        if optional is ctrl._no_optional:
            optional = np.empty(layout.optional_size)
        null_space.fill(layout.optional(optional, POSTURE), q, dq)
    else:  # nu = 0: the stage skips it
        ks_options = resting
    out = np.empty(layout.out_size)
    s_z, s_J, s_error, s_dq_r, s_ddq_r, s_s, s_rates, s_vel = layout.slices
    z_hat, J, error, dq_r, ddq_r, s, rates = (out[s_z], out[s_J].reshape(layout.shape_J), out[s_error],
                                              out[s_dq_r], out[s_ddq_r], out[s_s], out[s_rates])
    est, elapsed = state.estimates, t - state.t0
    sigma, lam, bad = ctrl._stage_kernels.kinematic_stage(
        Kr, R_ee, optional, est, q, dq, x, dx, x_d, dx_d, ddx_d, elapsed, out,
        layout.consts, layout.ints, ks_options)
    if bad >= 0 and check:
        raise NonFiniteInput(INPUTS[bad])
    if ctrl.least_squares:  # the inverse's own damping: no damped step, no null-space mu
        lam = 0.0
    if ctrl.strict and sigma < ctrl.rank_threshold and bad < 0:
        raise RankDeficientJacobian(sigma, ctrl.rank_threshold)
    if not ctrl.uses_dynamics:  # eq. 39's command, led by the declared servo lag (kinematic.py)
        if ctrl._reference_rate:
            return StepResult(dq_r + ctrl.servo_time_constant * ddq_r, rates, error, z_hat, sigma, s, dq_r,
                              ddq_r, lam > 0.0, J)
        return StepResult(dq_r.copy(), rates, error, z_hat, sigma, s, dq_r, None, lam > 0.0, J)
    tau = np.empty(ctrl.n)
    if bad >= 0:  # a non-finite input: NaN out, as from the kernel
        tau[:] = rates[:] = np.nan
        return StepResult(tau, rates, error, z_hat, sigma, s, dq_r, ddq_r, False, J)
    Ys = ctrl.dynamics.raw(q, dq, dq_r, ddq_r, out[s_vel].reshape(layout.shape_velocities))  # (scratch)
    rest = ctrl.rest_gravity
    Yg = rest.call(q, Ys, dx_d, ddx_d, elapsed)  # absent: the published Y_d
    ctrl._torque.dynamic_stage(*Ys, Yg, est, s, J, lam * lam * ctrl._k_mean, tau, rates, *ds_consts)
    rest.limit(rates, Yg)  # at rest: the gain bounded at the held pose (rest_gravity.py)
    return StepResult(tau, rates, error, z_hat, sigma, s, dq_r, ddq_r, lam > 0.0, J)
