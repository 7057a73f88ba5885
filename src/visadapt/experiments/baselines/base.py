"""What every baseline shares: the controller contract and the estimated image model.

A baseline is an object with the contract of :class:`visadapt.laws.Controller`
(``name``, ``command_kind``, ``estimates`` / ``set_estimates``, ``split_estimates``,
``estimate_slices``, ``start(t, *, q, x, x_d)`` and a **pure** keyword-only
``step(t, *, q, dq, x, dx, x_d, dx_d, ddx_d) -> StepResult``; the caller integrates the
estimates), so the simulator, the scenarios and the comparison drive it unchanged.

:class:`ImageModel` evaluates the estimated camera x kinematics model with the law kernels of
:mod:`visadapt.laws.image_model` (``weights``, ``image_jacobian``, ``kinematic_regressors``):
nothing of the image model is written again here. For feature point k (eqs. 4-10):

.. math::
    \\hat z_k = A_k \\hat c_z + \\hat b_z,\\qquad
    \\hat N_k \\hat J_k(x) = \\hat J^\\perp_{z,k} - x_k \\hat J_{z,k}\\quad [px\\,m/rad]

so that the estimated overall image Jacobian of classical servoing is
``J^(q, x) = Z^^-1 (J^_perp - X J^_z)`` [px/rad] (the depth as a *denominator*, eq. 4).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from ..._numerics import jit
from ...errors import NonFiniteInput, ShapeError, as_vector
from ...laws.kinematic import KinematicController
from ...laws.state import ControllerState
from ...laws.step_result import StepResult

_INPUTS = ("q", "dq", "x", "dx", "x_d", "dx_d", "ddx_d")


class ImageModel:
    """The estimated image model of an :class:`~visadapt.regressors.image.ImageRegressor`.

    Args:
        image: the image regressor (declares a_z (m1,), a_z_perp (m2,)).
        backend: "auto", "numba" or "numpy" (as the paper's controllers).
    """

    def __init__(self, image, backend: str = "auto"):
        self.image = image
        self.N, self.n, self.m1, self.m2 = image.N, image.n, image.m1, image.m2
        # a kinematic controller lends its feature kinematics (same backend, same layout)
        self._core = KinematicController(image, a_z_hat=np.zeros(image.m1),
                                         a_zperp_hat=np.zeros(image.m2), backend=backend)
        self.backend = self._core.backend
        self.kernels = jit.backend("visadapt.laws.image_model", self.backend)
        self.rates = jit.backend("visadapt.laws.estimate_rates", self.backend)
        self.constants = image.law_constants().args()

    def features(self, q, dq=None):
        """``(A, JA, dJA, dA)`` at q [rad] (along dq [rad/s] when given)."""
        return self._core.features(q, dq)

    def weights(self, a_z, a_perp):
        """``(cz, cp, bz)`` of the model for parameters a_z, a_perp."""
        return self.kernels.weights(*self.constants, np.ascontiguousarray(a_z, dtype=float),
                                np.ascontiguousarray(a_perp, dtype=float))

    def depth(self, A, w) -> np.ndarray:
        """Depths (N,) [m] of the points for weights ``w = (cz, cp, bz)``."""
        return A @ w[0] + w[2]

    def interaction(self, JA, w, x) -> np.ndarray:
        """``J_perp - X J_z`` (2N, n) [px m/rad] at image points x (2N,) [px]: eq. 20's
        kernel with the current point instead of the mid-point (classical servoing)."""
        return self.kernels.image_jacobian(JA, w[0], w[1], np.ascontiguousarray(x, dtype=float))

    def regressors(self, A, JA, xi, phi, mid):
        """``(Y_z*, Y_perp)`` of :func:`visadapt.laws.image_model.kinematic_regressors`:
        ``Y_z* a_z = phi (z - z0) + mid (J_z - J0) xi`` and ``Y_perp a_perp = (J_perp - Jp0) xi``
        row-wise, for joint velocity xi (n,) and image vectors phi, mid (2N,)."""
        c = self.constants
        return self.kernels.kinematic_regressors(A, JA, c[0], c[2], c[4], np.ascontiguousarray(xi, float),
                                             np.ascontiguousarray(phi, float),
                                             np.ascontiguousarray(mid, float))

    def overall_jacobian(self, JA, w, x, z) -> np.ndarray:
        """The classical image Jacobian ``J = Z^-1 (J_perp - X J_z)`` (2N, n) [px/rad] for
        depths z (N,) [m] (divides by z: undefined at z = 0)."""
        return self.interaction(JA, w, x) / np.repeat(z, 2)[:, None]


def pinv(J: np.ndarray, rcond: float = 1e-9):
    """Moore-Penrose pseudo-inverse of J (any shape) by SVD, singular values below
    ``rcond * sigma_max`` treated as zero (``rcond`` dimensionless); returns
    ``(J^+, sigma_min of the kept ones)``."""
    U, S, Vt = np.linalg.svd(J, full_matrices=False)
    keep = S > rcond * (S[0] if S.size else 0.0)
    if not np.any(keep):
        return np.zeros(J.T.shape), 0.0
    inv = np.where(keep, 1.0 / np.where(keep, S, 1.0), 0.0)
    return (Vt.T * inv) @ U.T, float(S[keep][-1])


class Baseline(ABC):
    """Estimates as explicit state and the checked public step of the contract.

    Subclasses set ``name``, ``command_kind``, ``n`` (joint velocities), ``nq``, ``N`` and
    call :meth:`_init_estimates`; they implement ``_evaluate(t, q, dq, x, dx, x_d, dx_d,
    ddx_d, est) -> StepResult`` (pure) and may override :meth:`split_estimates`.
    """

    name = "baseline"
    command_kind = "velocity"
    uses_dynamics = False

    def _init_estimates(self, value) -> None:
        self.initial_estimates = np.array(value, dtype=float).ravel()
        self._est = self.initial_estimates.copy()
        self._t0 = 0.0

    @property
    def estimates(self) -> np.ndarray:
        """The estimate vector (a copy)."""
        return self._est.copy()

    def set_estimates(self, value) -> None:
        """Replace the estimates. Raises ShapeError / NonFiniteInput."""
        self._est = as_vector(value, "estimates", self._est.size).copy()

    def reset(self) -> None:
        """Back to the initial estimates."""
        self._est = self.initial_estimates.copy()

    def estimate_slices(self) -> tuple[slice, slice, slice]:
        """Where (a_d_hat, a_z_hat, a_zperp_hat) sit in :attr:`estimates` (empty: none)."""
        e = slice(0, 0)
        return e, e, e

    def split_estimates(self, value=None):
        """(a_d_hat or None, a_z_hat, a_zperp_hat) of ``value`` (default: current)."""
        v = self._est if value is None else np.asarray(value, dtype=float)
        d, z, p = self.estimate_slices()
        return (v[d] if d.stop > d.start else None), v[z], v[p]

    def start(self, t: float = 0.0, *, q, x, x_d) -> None:
        """Record the start time t [s] (nothing else depends on the start)."""
        if not np.isfinite(t):
            raise NonFiniteInput("t")
        self._t0 = float(t)

    # -- the state interface of visadapt.laws.Controller ----------------------------------------
    def initial_state(self, estimates=None) -> ControllerState:
        """The state before the start: the initial (or given) estimates (a baseline needs no
        start to step)."""
        est = np.array(self.initial_estimates if estimates is None else
                       as_vector(estimates, "estimates", self.initial_estimates.size))
        est.flags.writeable = False
        return ControllerState(est)

    def begin(self, t: float = 0.0, *, q, x, x_d, state: ControllerState | None = None
              ) -> ControllerState:
        """The started state: t0 = t [s] (:meth:`start` records it for the gain ramps)."""
        self.start(t, q=q, x=x, x_d=x_d)
        state = self.initial_state() if state is None else state
        return state._replace(t0=float(t), started=True)

    def step_unchecked(self, state: ControllerState, measurement, reference) -> StepResult:
        """The step on trusted inputs (the loops), on ``state``'s estimates."""
        return self._evaluate(*measurement, *reference, state.estimates)

    def step(self, *args, **kwargs) -> StepResult:
        """``step(state, measurement, reference)`` (pure, as :meth:`Controller.step`) or the
        keyword form ``step(t, *, q, dq, x, dx, x_d, dx_d, ddx_d)`` on the object's own
        estimates: time t [s], q (nq,) [rad], dq (n,) [rad/s], image x, dx and target x_d,
        dx_d, ddx_d (2N,) [px, px/s, px/s^2]. Pure (changes nothing).

        Raises:
            ShapeError, NonFiniteInput: naming the bad argument.
        """
        if len(args) == 3 and not kwargs and isinstance(args[0], ControllerState):
            state, (t, q, dq, x, dx), (x_d, dx_d, ddx_d) = args
            est = state.estimates
        else:
            (t,), est = args, self._est
            q, dq, x, dx = kwargs["q"], kwargs["dq"], kwargs["x"], kwargs["dx"]
            x_d, dx_d, ddx_d = kwargs["x_d"], kwargs["dx_d"], kwargs["ddx_d"]
        nI = 2 * self.N
        args = []
        for arr, name, size in zip((q, dq, x, dx, x_d, dx_d, ddx_d), _INPUTS,
                                   (self.nq, self.n, nI, nI, nI, nI, nI), strict=True):
            a = np.ascontiguousarray(arr, dtype=float)
            if a.shape != (size,):
                raise ShapeError(name, (size,), a.shape)
            if not np.all(np.isfinite(a)):
                raise NonFiniteInput(name)
            args.append(a)
        if not np.isfinite(t):
            raise NonFiniteInput("t")
        return self._evaluate(float(t), *args, est)

    @abstractmethod
    def _evaluate(self, t, q, dq, x, dx, x_d, dx_d, ddx_d, est=None) -> StepResult:
        """The law at time t [s] on checked inputs and the estimates ``est`` (default: the
        object's own) (pure); each baseline writes its own."""
