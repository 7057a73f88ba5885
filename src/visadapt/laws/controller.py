"""The controller object: validated gains, explicit state, and a pure step.

State and contract
------------------
* **State** is a value, :class:`~visadapt.laws.state.ControllerState`: the estimates
  ``[a_d_hat, a_z_hat, a_zperp_hat]`` (a_d_hat absent for eq. 39), the start time t0 (robust
  mode's gain ramp runs on ``t - t0``), robust mode's damping and rank-guard thresholds from
  sigma_min(J*^) at the start, and the image observer's noise level (the dead zone's).
  :meth:`Controller.initial_state` and :meth:`Controller.begin` make it; nothing else changes it.
* :meth:`Controller.step` ``(state, measurement, reference)`` is a **pure function**: the
  same inputs give the same result, and it changes nothing. It returns the command, the
  estimate *rates* and J*^; **the caller integrates the estimates** (forward Euler at the
  control period on a real robot, ``state.advance(rates, T)``, or together with the plant in
  a continuous-time simulation, ``state.with_estimates(a)``).
* The keyword form works on the object's own copy of the state (:mod:`.own_state`).

Which arithmetic runs is declared by ``backend`` ("numba": the law kernels of
:mod:`visadapt.laws.law` compiled; "numpy": the same source as plain numpy; "auto": numba
when installed). Robots whose kinematics are not a plain serial chain take their feature
kinematics from :meth:`~visadapt.regressors.kinematic.KinematicRegressor.compute`.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .._numerics.absent import absent
from .._numerics.jit import backend as kernels
from .._numerics.jit import resolve as resolve_backend
from ..adaptation.rest_gravity import RestGravity
from ..errors import (
    InvalidGain,
    NonFiniteInput,
    ShapeError,
    VisadaptError,
    as_vector,
)
from .bounded import bounds
from .evaluation import INPUTS, evaluate
from .gains import Gains
from .joint_limits import NullSpaceVelocity
from .own_state import OwnState
from .rank_certificate import certify
from .robust import Robustness, start_thresholds
from .stage_records import WITH_POSTURE, StageLayout, stage_options
from .state import ControllerState, Measurement, Reference
from .step_result import StepResult
from .torque import NULL_SPACE_RANK_REVEALING, dynamic_constants

_UNSET = object()
_FLOAT = np.dtype(np.float64)


class Controller(OwnState):
    """Base of the three adaptive laws; a subclass declares which law it is.

    Class attributes a law declares: ``name``, ``command_kind`` ("torque" / "velocity"),
    ``uses_dynamics``, ``adapts_with_reference`` (the kinematic regressors use dq_r, eqs.
    30-31 and 39, or dq, eqs. 37-38) and ``torque_law`` (the feedback of
    :func:`visadapt.laws.torque.feedback`, None for eq. 39).

    Args:
        image: :class:`visadapt.regressors.image.ImageRegressor` (camera x kinematics).
        dynamics: :class:`visadapt.regressors.dynamic.DynamicRegressor` (torque laws only).
        gains: :class:`Gains` (default: the paper's).
        a_z_hat, a_zperp_hat: initial estimates of a_z (m1,) and a_z_perp (m2,).
        a_d_hat: initial dynamic estimate (p,) (torque laws only).
        robust: None for the paper's exact laws (paper mode), or :class:`Robustness`.
        strict: raise :class:`RankDeficientJacobian` when sigma_min(J*^) < ``rank_threshold``.
        rank_threshold: sigma_min below which J*^ counts as rank deficient [px m/rad].
        posture_gain: k_n [1/s] of the redundancy option (n > 2N), off (0) by default: dq_r
            gains ``(I - J*^+ J*^) k_n (q_rest - q)``, which leaves ``J*^ dq_r = z_hat dx_r``
            (so eqs. 26-27 and the proofs) unchanged; its time derivative enters eq. 23.
        q_rest: rest configuration of the posture term (nq,) (default: neutral). Robust
            mode adds its joint-limit term to the same null-space velocity
            (:mod:`visadapt.laws.joint_limits`).
        backend: "auto", "numba" or "numpy" (module docstring).
        parameter_set: robust mode: a :class:`~visadapt.adaptation.parameter_sets.KinematicBox`
            to project the kinematic estimates onto and certify the start over (:mod:`.bounded`).

    With ``robust.least_squares`` (2N above the rank of J*^, outside Theorem 1) eq. 22's inverse is
    the damped least-squares one (:func:`~visadapt.laws.robust.least_squares_gram`), eq. 23 its
    exact rate (the same formula); the damping thresholds and the rank guard are off and the
    null-space damping solves by eigenvalues.

    Raises:
        InvalidGain, ShapeError, InputError: bad gains, estimates or options.
    """

    name = "controller"
    command_kind = "torque"
    uses_dynamics = True
    adapts_with_reference = True
    torque_law: int | None = None
    servo_time_constant: float = 0.0  # T [s] of the servo eq. 39's command leads (kinematic.py)

    def __init__(self, image, dynamics=None, gains: Gains | None = None, *, a_z_hat, a_zperp_hat,
                 a_d_hat=None, robust: Robustness | None = None, strict: bool = False,
                 rank_threshold: float = 1e-6, posture_gain: float = 0.0, q_rest=None,
                 backend: str = "auto", parameter_set=None):
        self.image = image
        robot = image.robot
        self._model = robot.model
        self.n, self.N, self.nq = image.n, image.N, robot.model.nq
        self.m1, self.m2 = image.m1, image.m2
        if self.uses_dynamics and dynamics is None:
            raise ShapeError("dynamics", ("DynamicRegressor",), ("None",))
        self.dynamics = dynamics if self.uses_dynamics else None
        self.p = dynamics.p if self.uses_dynamics else 0
        self.gains = gains or Gains.paper()
        self.gain_matrices = self.gains.matrices(self.n, 2 * self.N, self.p, self.m1, self.m2)
        if robust is not None and not isinstance(robust, Robustness):
            raise InvalidGain("robust", f"must be a Robustness or None, got {type(robust).__name__}")
        self.robust = robust
        self.least_squares = bool(robust is not None and robust.least_squares)
        self.strict = bool(strict)
        self.rank_threshold = float(rank_threshold)
        parts = [as_vector(a_d_hat, "a_d_hat", self.p)] if self.uses_dynamics else []
        parts += [as_vector(a_z_hat, "a_z_hat", self.m1), as_vector(a_zperp_hat, "a_zperp_hat", self.m2)]
        self.initial_estimates = np.concatenate(parts)
        self._sl_d = slice(0, self.p)
        self._sl_z = slice(self.p, self.p + self.m1)
        self._sl_perp = slice(self.p + self.m1, self.p + self.m1 + self.m2)
        self._sl_kin = slice(self.p, self.p + self.m1 + self.m2)
        nI = (2 * self.N,)
        self._input_shapes = ((self.nq,), (self.n,), nI, nI, nI, nI, nI)
        self._shapes_qvx = self._input_shapes[:3]
        self.backend = resolve_backend(backend)
        limits = robust is not None and not self.least_squares  # robust mode's limit term
        self.null_space = NullSpaceVelocity(
            self._model, posture_gain, q_rest, robust.limit_band if limits else 0.0,
            float(self.gain_matrices.alpha),
            kernels("visadapt.laws.joint_limits", self.backend).add_limit_velocity, robot.chain)
        self.posture_gain, self.q_rest = self.null_space.posture_gain, self.null_space.q_rest
        if self.posture_gain and self.least_squares:
            raise InvalidGain("posture_gain", "the posture option needs eq. 22's reference "
                              "(n > 2N), not the least-squares one")
        self._reference_rate = bool(self.uses_dynamics or self.servo_time_constant > 0.0)
        self._stage_kernels = kernels("visadapt.laws.law", self.backend)
        self._torque = kernels("visadapt.laws.torque", self.backend)
        self._ic = image.law_constants().args()
        kin = image.kin
        if kin.fused_available():
            fz = kin._fz
            self._kinematics = kernels("visadapt.regressors.kinematic", self.backend).feature_kinematics
            self._kin_consts = (fz["BigT"], *fz["csr"])
        else:
            self._kinematics = None
            self._kin_consts = (absent(2), absent(1, np.int64), absent(1, np.int64), absent())
        self._no_raw = (absent(2), np.zeros((3, 3)))  # Kr absent: the generic route
        self._damp_null_space = bool(robust is not None and robust.null_space_damping)
        if self._damp_null_space and self.least_squares:  # J*^ may be exactly rank deficient
            self._damp_null_space = NULL_SPACE_RANK_REVEALING
        self._split_gravity = bool(self.uses_dynamics and dynamics.split_gravity)
        self.rest_gravity = RestGravity(dynamics, robust is not None and robust.rest_gravity, self.gain_matrices,
                                        self.backend)
        self._k_mean = float(np.trace(self.gain_matrices.K)) / self.n  # the null-space regularisation scale
        self.parameter_set, self.leak_rate, self.leak_sets, self._project = bounds(self, parameter_set)
        self._layout = self._stage_layout()
        self._no_optional, self._options_key, self._options_value = absent(), (_UNSET, _UNSET, _UNSET), None
        self._base_key, self._base = _UNSET, None
        self.reset()
        if self.backend == "numba":
            self._warm_up()

    def _warm_up(self) -> None:
        """Load the kernels (compiled, or from Numba's cache) now, not in a control loop: a step on dummy inputs."""
        q, x = pin.neutral(self._model), np.full(2 * self.N, 1.0)
        state = self.initial_state()._replace(started=True)
        strict, self.strict = self.strict, False
        try:
            evaluate(self, state, 0.0, q, np.zeros(self.n), x, 0 * x, 0.5 * x, 0 * x, 0 * x)
        except (np.linalg.LinAlgError, VisadaptError):
            pass
        finally:
            self.strict = strict
        self.null_space.warm_up()  # (a fault of the step does not matter: it changes nothing)

    # -- state: values ---------------------------------------------------------------------------
    def initial_state(self, estimates=None) -> ControllerState:
        """The state before the start: the initial (or given) estimates; in robust mode with
        relative thresholds not started (:meth:`begin` fixes them), else ready to step.

        Raises:
            ShapeError, NonFiniteInput: bad ``estimates``."""
        est = self.initial_estimates if estimates is None else as_vector(
            estimates, "estimates", self.initial_estimates.size)
        est = est.copy()
        est.flags.writeable = False
        rb = self.robust
        if rb is None:
            return ControllerState(est, 0.0, True, (0.0, 0.0), None, None)
        if rb.needs_start:
            return ControllerState(est, 0.0, False, None, None, None)
        if self.least_squares:
            return ControllerState(est, 0.0, True, (0.0, 0.0), None, None)
        return ControllerState(est, 0.0, True, rb.thresholds(0.0), rb.rank_loss_threshold(0.0), None)

    def begin(self, t: float = 0.0, *, q, x, x_d, state: ControllerState | None = None
              ) -> ControllerState:
        """The started state: t0 = t [s] and, in robust mode, the thresholds relative to
        sigma_min(J*^(q, x, x_d)) at the state's estimates (default :meth:`initial_state`) and,
        with a parameter set, its rank certificate (else :class:`~visadapt.errors.UncertifiedStart`).

        Args:
            t: start time [s] (the gain ramp runs on t - t0).
            q: configuration (nq,); x, x_d: measured and desired image points (2N,) [px].
        """
        if not np.isfinite(t):
            raise NonFiniteInput("t")
        state = self.initial_state() if state is None else state
        q, x, x_d = self._checked((q, x, x_d), ("q", "x", "x_d"))
        thresholds, rank_loss = state.thresholds or (0.0, 0.0), state.rank_loss
        if self.least_squares:  # the inverse's truncation and damping replace the thresholds
            thresholds, rank_loss = (0.0, 0.0), None
        elif self.robust is not None:  # the condition-number bound for a wide J*^ only (a
            # tall one, more image rows than joints, is least squares: outside Theorem 1)
            thresholds, rank_loss = start_thresholds(
                self.robust, self.image_jacobian(q, x, x_d, state.estimates), 2 * self.N <= self.n)
            if self.parameter_set is not None:  # UncertifiedStart: refused before any step
                certify(self, self.parameter_set, (q, x, x_d), self.robust.damping_rel, state.estimates)
        return state._replace(t0=float(t), started=True, thresholds=thresholds,
                              rank_loss=rank_loss, noise_px=None, project=self._project)

    def dead_zone(self, state: ControllerState, at_rest: bool = False) -> float:
        """The kinematic dead zone [px] (``at_rest``: a held set-point's): Robustness.noise_zone_factor."""
        rb = self.robust
        if rb is None or state.thresholds is None:
            return 0.0
        width, factor = float(rb.dead_zone), rb.noise_zone_factor(at_rest)
        if factor > 0 and state.noise_px is not None:  # always (noise_bias.py)
            width = max(width, factor * math.sqrt(2 * self.N) * state.noise_px)
        return width

    def _options(self, state: ControllerState):
        """``(kinematic_stage options, dynamic_stage constants)`` for ``state``
        (:func:`~visadapt.laws.stage_records.stage_options`), memoised: they change at the
        start only, and the options with the observer's noise estimate."""
        key = (state.thresholds, state.rank_loss, state.noise_px)
        if key != self._options_key:
            if key[:2] != self._base_key:
                self._base_key, self._base = key[:2], self._dynamic_constants(state)
            on = stage_options(self, state).array()  # and without nu (0: no joint in its band)
            self._options_value = on, self._base, np.where(np.arange(on.size) == WITH_POSTURE, 0.0, on)
        self._options_key = key
        return self._options_value

    def _stage_layout(self) -> StageLayout:
        """The constant records of :func:`~visadapt.laws.law.kinematic_stage` (built once)."""
        N, n, a0, gm = self.N, self.n, self.initial_estimates, self.gain_matrices
        BigT, indptr, indices, values = self._kin_consts
        Ez, ez0, bz_row, _, Ep, ep0 = self._ic
        n_weights = Ez.shape[0]  # the image model's weights per point (cz (n_w,))
        torque = self.uses_dynamics
        nt = n if torque else 0
        nr = n if self._reference_rate else 0  # eq. 23 (ddq_r): the torque laws, eq. 39's lead
        outputs = ((N,), (2 * N, n), (2 * N,), (n,), (nr,), (n,), (a0.size,), (2, nt))
        generic = self._kinematics is None  # the feature kinematics come from Python
        features = (((N, n_weights), (N, n, n_weights), (N, nr, n_weights), (N, n_weights if nr else 0))
                    if generic else ((0, 0), (0, 0, 0), (0, 0, 0), (0, 0)))
        posture = (2, n) if self.null_space.active else (2, 0)
        arrays = (BigT, values, Ez, ez0, bz_row, Ep, ep0, *self.leak_sets[1:], gm.Gamma_z, gm.Gamma_perp)
        return StageLayout(arrays, indptr, indices, outputs, (*features, posture))

    def _dynamic_constants(self, state: ControllerState):
        """The constant arguments of :func:`~visadapt.laws.torque.dynamic_stage` (None: eq. 39)."""
        if not self.uses_dynamics:
            return None
        robust = self.robust is not None and state.thresholds is not None
        gm, normalised = self.gain_matrices, robust and self.robust.normalised_transpose
        return dynamic_constants(self.dynamics.assembly, self.leak_sets[0], gm.K, gm.K1, gm.Gamma_d, self.torque_law,
                                 self._damp_null_space, self.leak_rate if robust else 0.0, normalised)

    # -- evaluation ------------------------------------------------------------------------------
    def _checked(self, arrays, names):
        sizes = {"q": self.nq, "dq": self.n}
        out = [np.ascontiguousarray(arr, dtype=float) for arr in arrays]
        for a, name in zip(out, names, strict=True):
            size = sizes.get(name, 2 * self.N)
            if a.shape != (size,):
                raise ShapeError(name, (size,), a.shape)
            if not np.all(np.isfinite(a)):
                raise NonFiniteInput(name)
        return out

    def features(self, q, dq=None):
        """Feature kinematics ``(A, JA, dJA, dA)`` at q along dq (law layout, see
        :mod:`visadapt.laws.law`), with this controller's backend."""
        if self._kinematics is None:
            return self.image.kin.fused(q, dq)
        return self._kinematics(*self.image.kin.raw(q), *self._kin_consts, self.N, self.n,
                                absent() if dq is None else dq, dq is not None)

    def image_jacobian(self, q, x, x_d, estimates=None) -> np.ndarray:
        """J*^ (2N, n) [px m/rad] (eq. 20) at q for the current (or given) estimates (the
        numpy kernels: a one-off evaluation, as in :meth:`start`)."""
        _, a_z, a_perp = self.split_estimates(estimates)
        A, JA, _, _ = self.image.kin.fused(np.asarray(q, dtype=float))
        image_model = kernels("visadapt.laws.image_model", "numpy")
        cz, cp, _ = image_model.weights(*self._ic, a_z, a_perp)
        return image_model.image_jacobian(JA, cz, cp, 0.5 * (np.asarray(x, float) + np.asarray(x_d, float)))

    def step(self, state=None, measurement=None, reference=None, **keywords) -> StepResult:
        """One evaluation of the law: ``step(state, measurement, reference)``, pure.

        Args:
            state: :class:`~visadapt.laws.state.ControllerState` (:meth:`initial_state`,
                :meth:`begin`; the caller integrates: ``state.advance(rates, dt)``).
            measurement: :class:`~visadapt.laws.state.Measurement` ``(t, q, dq, x, dx)``:
                time [s] (the gain ramp runs on ``t - t0``), configuration (nq,), joint
                velocity (nv,) [rad/s], image points and velocities (2N,) [px, px/s].
            reference: :class:`~visadapt.laws.state.Reference` ``(x_d, dx_d, ddx_d)``
                (2N,) [px, px/s, px/s^2].

        The keyword form ``step(t, *, q, dq, x, dx, x_d, dx_d, ddx_d)`` steps on
        :attr:`state` (the object's own copy, :meth:`start` / :meth:`set_estimates`).

        Raises:
            ShapeError, NonFiniteInput: naming the bad argument; NotStarted: robust mode
            before :meth:`begin`; RankDeficientJacobian: strict mode.
        """
        if keywords or not isinstance(state, ControllerState):
            return self._keyword_step(state, measurement, reference, keywords)
        t, q, dq, x, dx = measurement
        x_d, dx_d, ddx_d = reference
        asarray, f8 = np.ascontiguousarray, _FLOAT  # (a dtype object: no conversion per call)
        q, dq, x, dx = asarray(q, f8), asarray(dq, f8), asarray(x, f8), asarray(dx, f8)
        x_d, dx_d, ddx_d = asarray(x_d, f8), asarray(dx_d, f8), asarray(ddx_d, f8)
        shape_q, shape_v, shape_x = self._shapes_qvx
        if (q.shape != shape_q or dq.shape != shape_v or x.shape != shape_x or dx.shape != shape_x
                or x_d.shape != shape_x or dx_d.shape != shape_x or ddx_d.shape != shape_x):
            for arr, name, shape in zip((q, dq, x, dx, x_d, dx_d, ddx_d), INPUTS,
                                        self._input_shapes, strict=True):
                if arr.shape != shape:
                    raise ShapeError(name, shape, arr.shape)
        if not math.isfinite(t):
            raise NonFiniteInput("t")
        return evaluate(self, state, float(t), q, dq, x, dx, x_d, dx_d, ddx_d, True)

    def step_unchecked(self, state: ControllerState, measurement: Measurement,
                       reference: Reference) -> StepResult:
        """:meth:`step` for a caller that guarantees C-contiguous float arrays of the right
        shapes (the loops, after one checked step); a non-finite input gives NaN outputs."""
        return evaluate(self, state, *measurement, *reference)
