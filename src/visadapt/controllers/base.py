"""What every controller returns, and the interface a simulator or a real robot drives.

A controller is a small object: validated gains, and explicit state (the estimates
``a_d_hat``, ``a_z_hat``, ``a_zperp_hat``, stacked in :attr:`Controller.estimates`).
Its :meth:`Controller.step` is pure: it reads the measurements and the desired image
trajectory, and returns the command and the estimate *rates*; integrating the rates
(forward Euler at the control period on a real robot, or together with the plant in a
continuous-time simulation) is the caller's job, via :meth:`Controller.set_estimates`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StepResult:
    """Output of one controller step.

    Attributes:
        command: joint torque tau [N m] (``command_kind == "torque"``) or joint velocity
            command [rad/s] (``"velocity"``), size n.
        rates: time derivative of :attr:`Controller.estimates` (same layout).
        error: image error Delta x = x - x_d (2N,) [px].
        z_hat: estimated depth of each feature point (N,) [m] (an estimate, not a measurement).
        sigma_min: smallest singular value of the estimated Jacobian J*^ [px m/rad].
        s: sliding vector s = dq - dq_r (n,) [rad/s] (zero for the kinematic scheme).
        dq_r: joint reference velocity (eq. 22) [rad/s].
        ddq_r: joint reference acceleration (eq. 23) [rad/s^2] (None for the kinematic scheme).
        damped: whether the pseudo-inverse was damped (rank-loss guard active).
    """

    command: np.ndarray
    rates: np.ndarray
    error: np.ndarray
    z_hat: np.ndarray
    sigma_min: float
    s: np.ndarray
    dq_r: np.ndarray
    ddq_r: np.ndarray | None = None
    damped: bool = False


# ---------------------------------------------------------------------------------------------
# The shared machinery of the three laws
# ---------------------------------------------------------------------------------------------

from ..errors import NonFiniteInput, RankDeficientJacobian, ShapeError, as_vector  # noqa: E402
from ..regressors import image as im  # noqa: E402
from .gains import Gains  # noqa: E402
from .reference import reference_acceleration, reference_velocity  # noqa: E402
from .robust import Robustness, guard_factor  # noqa: E402


class Controller:
    """Base of the adaptive laws: gains, estimates, and the step shared by all three.

    Subclasses choose the velocity the kinematic adaptation uses (``dq_r``, eqs. 30-31 and
    39, or ``dq``, eqs. 37-38), the feedback term (``-K s``, eq. 28, or
    ``-J*^T K1 J*^ s``, eq. 35) and whether there are dynamics (torque) or not (eq. 39).

    Args:
        image: :class:`visadapt.regressors.image.ImageRegressor` (camera x kinematics).
        dynamics: :class:`visadapt.regressors.dynamic.DynamicRegressor` (torque laws only).
        gains: :class:`Gains`.
        a_z_hat, a_zperp_hat: initial estimates of a_z (m1,) and a_z_perp (m2,).
        a_d_hat: initial dynamic estimate (p,) (torque laws only).
        robust: None for the paper's exact laws (paper mode), or :class:`Robustness`.
        strict: raise :class:`RankDeficientJacobian` when sigma_min(J*^) < ``rank_threshold``
            instead of continuing (paper mode) or damping (robust mode).
        rank_threshold: sigma_min below which J*^ counts as rank deficient [px m/rad].
    """

    name = "controller"
    command_kind = "torque"
    uses_dynamics = True
    adapts_with_reference = True  # eqs. 30-31 use dq_r; eqs. 37-38 use dq

    def __init__(self, image, dynamics=None, gains: Gains | None = None, *, a_z_hat, a_zperp_hat,
                 a_d_hat=None, robust: Robustness | None = None, strict: bool = False,
                 rank_threshold: float = 1e-6):
        self.image = image
        self.n = image.n
        self.N = image.N
        self.m1, self.m2 = image.m1, image.m2
        if self.uses_dynamics:
            if dynamics is None:
                raise ShapeError("dynamics", ("DynamicRegressor",), ("None",))
            self.dynamics = dynamics
            self.p = dynamics.p
        else:
            self.dynamics = None
            self.p = 0
        self.gains = gains or Gains.paper()
        self.G = self.gains.matrices(self.n, 2 * self.N, self.p, self.m1, self.m2)
        self.robust = robust
        self.strict = bool(strict)
        self.rank_threshold = float(rank_threshold)
        parts = [as_vector(a_d_hat, "a_d_hat", self.p)] if self.uses_dynamics else []
        parts += [as_vector(a_z_hat, "a_z_hat", self.m1), as_vector(a_zperp_hat, "a_zperp_hat", self.m2)]
        self._est = np.concatenate(parts)
        self.initial_estimates = self._est.copy()
        self._sl_d = slice(0, self.p)
        self._sl_z = slice(self.p, self.p + self.m1)
        self._sl_perp = slice(self.p + self.m1, self.p + self.m1 + self.m2)
        self._thresholds = None  # robust mode: (damping, guard) sigma thresholds

    # -- state -----------------------------------------------------------------------------------
    @property
    def estimates(self) -> np.ndarray:
        """All estimates, stacked [a_d_hat, a_z_hat, a_zperp_hat] (a_d_hat absent for eq. 39)."""
        return self._est.copy()

    def set_estimates(self, value) -> None:
        self._est = as_vector(value, "estimates", self._est.size).copy()

    def split_estimates(self, value=None):
        """(a_d_hat or None, a_z_hat, a_zperp_hat) of ``value`` (default: current)."""
        v = self._est if value is None else np.asarray(value, dtype=float)
        a_d = v[self._sl_d] if self.uses_dynamics else None
        return a_d, v[self._sl_z], v[self._sl_perp]

    def reset(self) -> None:
        """Back to the initial estimates (and forget robust-mode thresholds)."""
        self._est = self.initial_estimates.copy()
        self._thresholds = None

    def _robust_kinematic_rates(self, t, terms, ref, x, x_d, error, a_z, a_perp, da_z, da_perp,
                                Y_star, Y_perp):
        """Robust mode: ramp / dead zone, normalisation, sigma-modification, rank guard."""
        rb = self.robust
        f = rb.rate_factor(t, error)
        fz, fp = rb.normalisation(Y_star, Y_perp)
        da_z = f * fz * da_z + rb.leak(a_z, self.initial_estimates[self._sl_z])
        da_perp = f * fp * da_perp + rb.leak(a_perp, self.initial_estimates[self._sl_perp])
        damp_sigma, guard_sigma = self._thresholds
        if guard_sigma > 0 and ref.sigma_min < guard_sigma:
            dJ = im.J_star_rate_from_estimates(terms, x, x_d, da_z, da_perp)
            dsigma = float(ref.u_min @ dJ @ ref.v_min)
            g = guard_factor(ref.sigma_min, dsigma, guard_sigma, 0.5 * damp_sigma)
            da_z, da_perp = g * da_z, g * da_perp
        return da_z, da_perp

    # -- the law ---------------------------------------------------------------------------------
    # subclasses with dynamics define ``_feedback(s, ref) -> (n,)`` (eq. 28 or eq. 35)

    def step(self, t, q, dq, x, dx, x_d, dx_d, ddx_d) -> StepResult:
        """One evaluation of the law at time t [s].

        Args:
            q: joint configuration (nq,); dq: joint velocity (nv,) [rad/s].
            x, dx: measured image points and velocities, stacked (2N,) [px, px/s].
            x_d, dx_d, ddx_d: desired image trajectory (2N,) [px, px/s, px/s^2].
        """
        nI = 2 * self.N
        q = np.asarray(q, dtype=float)
        dq, x, dx = (np.asarray(v, dtype=float) for v in (dq, x, dx))
        x_d, dx_d, ddx_d = (np.asarray(v, dtype=float) for v in (x_d, dx_d, ddx_d))
        for nm, v, size in (("dq", dq, self.n), ("x", x, nI), ("dx", dx, nI), ("x_d", x_d, nI),
                            ("dx_d", dx_d, nI), ("ddx_d", ddx_d, nI)):
            if v.shape != (size,):
                raise ShapeError(nm, (size,), v.shape)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.isfinite(x))):
            raise NonFiniteInput("q, dq or x")

        a_d, a_z, a_perp = self.split_estimates()
        G = self.G
        alpha = G["alpha"]
        error = x - x_d
        needs_rate = self.uses_dynamics
        terms = self.image.evaluate(q, dq if needs_rate else None)
        z_hat = im.depth(terms, a_z)
        J_hat = im.J_star(terms, x, x_d, a_z, a_perp)
        damping = None
        if self.robust is not None:
            if self._thresholds is None:  # scale-aware thresholds from the first step
                sigma0 = float(np.linalg.svd(J_hat, compute_uv=False)[-1])
                self._thresholds = self.robust.thresholds(sigma0)
            damping = self.robust.damping_fn(self._thresholds[0])
        ref = reference_velocity(J_hat, z_hat, dx_d, error, alpha, damping)
        if self.strict and ref.sigma_min < self.rank_threshold:
            raise RankDeficientJacobian(ref.sigma_min, self.rank_threshold)

        # kinematic adaptation, eqs. 30-31 (xi = dq_r) or 37-38 (xi = dq)
        xi = ref.dq_r if self.adapts_with_reference else dq
        Y_star = im.Y_z_star(terms, xi, x + x_d, ref.dx_r)
        Y_perp = im.Y_z_perp(terms, xi)
        da_z = -G["Gamma_z"] @ (Y_star.T @ error)
        da_perp = G["Gamma_perp"] @ (Y_perp.T @ error)
        if self.robust is not None:
            da_z, da_perp = self._robust_kinematic_rates(t, terms, ref, x, x_d, error, a_z, a_perp,
                                                         da_z, da_perp, Y_star, Y_perp)

        s = dq - ref.dq_r
        if not self.uses_dynamics:
            rates = np.concatenate([da_z, da_perp])
            return StepResult(ref.dq_r.copy(), rates, error, z_hat, ref.sigma_min, s, ref.dq_r,
                              None, ref.damping > 0)

        # eq. 23 with the running estimate rates
        dJ_hat = im.J_star_rate(terms, x, x_d, dx, dx_d, a_z, a_perp, da_z, da_perp)
        dz_hat = im.depth_rate(terms, dq, a_z, da_z)
        ddx_r = ddx_d - alpha * (dx - dx_d)
        ddq_r = reference_acceleration(ref, dJ_hat, dz_hat, ddx_r)
        Y_d = self.dynamics(q, dq, ref.dq_r, ddq_r)
        tau = self._feedback(s, ref) + Y_d @ a_d                       # eq. 28 / 35
        if self.dynamics.has_offset:  # user coordinates pi = T a + pi0: known torque Y pi0
            tau = tau + self.dynamics.compute_with_offset(q, dq, ref.dq_r, ddq_r)[1]
        da_d = -G["Gamma_d"] @ (Y_d.T @ s)                              # eq. 29 / 36
        if self.robust is not None and self.robust.sigma_mod:
            da_d = da_d + self.robust.leak(a_d, self.initial_estimates[self._sl_d])
        rates = np.concatenate([da_d, da_z, da_perp])
        return StepResult(tau, rates, error, z_hat, ref.sigma_min, s, ref.dq_r, ddq_r,
                          ref.damping > 0)
