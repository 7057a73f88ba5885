"""What every controller returns, and the interface a simulator or a real robot drives.

A controller is a small object: validated gains, and explicit state (the estimates
``a_d_hat``, ``a_z_hat``, ``a_zperp_hat``, stacked in :attr:`Controller.estimates`).
Its :meth:`Controller.step` is pure: it reads the measurements and the desired image
trajectory, and returns the command and the estimate *rates*; integrating the rates
(forward Euler at the control period on a real robot, or together with the plant in a
continuous-time simulation) is the caller's job, via :meth:`Controller.set_estimates`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin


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

from ..errors import (  # noqa: E402
    InvalidGain,
    NonFiniteInput,
    RankDeficientJacobian,
    ShapeError,
    as_vector,
)
from ..regressors import image as im  # noqa: E402
from . import _kernels  # noqa: E402
from .gains import Gains  # noqa: E402
from .reference import (  # noqa: E402
    gram_inverse,
    reference_acceleration,
    reference_velocity,
    singular_pair,
)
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
        posture_gain: k_n [1/s] of the redundancy option (n > 2N), off (0) by default for
            fidelity to the paper: dq_r gains ``(I - J*^+ J*^) k_n (q_rest - q)``, which
            damps the null-space drift of the minimum-norm reference and leaves
            ``J*^ dq_r = z_hat dx_r`` (so eqs. 26-27 and the proofs) unchanged; its time
            derivative enters eq. 23.
        q_rest: rest configuration of the posture term (nq,) (default: neutral).
    """

    name = "controller"
    command_kind = "torque"
    uses_dynamics = True
    adapts_with_reference = True  # eqs. 30-31 use dq_r; eqs. 37-38 use dq

    def __init__(self, image, dynamics=None, gains: Gains | None = None, *, a_z_hat, a_zperp_hat,
                 a_d_hat=None, robust: Robustness | None = None, strict: bool = False,
                 rank_threshold: float = 1e-6, posture_gain: float = 0.0, q_rest=None):
        self.image = image
        self.n = image.n
        self._nq = int(getattr(getattr(image, "robot", None), "nq", -1))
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
        self._damping = None  # robust mode: (thresholds, damping function) cache
        self.posture_gain = float(posture_gain)
        if not np.isfinite(self.posture_gain) or self.posture_gain < 0:
            raise InvalidGain("posture_gain", f"must be >= 0, got {posture_gain}")
        model = getattr(getattr(image, "robot", None), "model", None)
        self._model = model
        self.q_rest = None
        if self.posture_gain:
            if model is None:
                raise InvalidGain("posture_gain", "needs an image regressor with a robot")
            self.q_rest = (pin.neutral(model) if q_rest is None
                           else as_vector(q_rest, "q_rest", model.nq).copy())
        # None: the generic path serves this arm (always with the posture option)
        self._fz = None if self.posture_gain else _FusedConstants.build(self)

    # -- state -----------------------------------------------------------------------------------
    @property
    def estimates(self) -> np.ndarray:
        """All estimates, stacked [a_d_hat, a_z_hat, a_zperp_hat] (a_d_hat absent for eq. 39)."""
        return self._est.copy()

    def set_estimates(self, value) -> None:
        self._est = as_vector(value, "estimates", self._est.size).copy()

    def estimate_slices(self) -> tuple[slice, slice, slice]:
        """Where a_d_hat, a_z_hat, a_zperp_hat sit in :attr:`estimates` (a_d_hat's slice is
        empty for eq. 39): ``split_estimates(v)[i]`` is ``v[slices[i]]`` (None if empty)."""
        return self._sl_d, self._sl_z, self._sl_perp

    def _set_estimates_trusted(self, value: np.ndarray) -> None:
        """:meth:`set_estimates` for a caller that passes a finite float array of the right
        size and does not modify it afterwards (the simulator): no check, no copy."""
        self._est = value

    def split_estimates(self, value=None):
        """(a_d_hat or None, a_z_hat, a_zperp_hat) of ``value`` (default: current)."""
        v = self._est if value is None else np.asarray(value, dtype=float)
        a_d = v[self._sl_d] if self.uses_dynamics else None
        return a_d, v[self._sl_z], v[self._sl_perp]

    def reset(self) -> None:
        """Back to the initial estimates (and forget robust-mode thresholds)."""
        self._est = self.initial_estimates.copy()
        self._thresholds = None
        self._damping = None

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

        Raises:
            ShapeError, NonFiniteInput: bad inputs; RankDeficientJacobian (strict mode).
        """
        nI = 2 * self.N
        asarray = np.ascontiguousarray  # (no copy for float arrays, the usual case)
        q, dq, x, dx = asarray(q, float), asarray(dq, float), asarray(x, float), asarray(dx, float)
        x_d, dx_d, ddx_d = asarray(x_d, float), asarray(dx_d, float), asarray(ddx_d, float)
        q_bad = q.ndim != 1 or (self._nq > 0 and q.shape[0] != self._nq)
        if (q_bad or dq.shape != (self.n,) or x.shape != (nI,) or dx.shape != (nI,)
                or x_d.shape != (nI,) or dx_d.shape != (nI,) or ddx_d.shape != (nI,)):  # fmt: skip
            if q_bad:
                raise ShapeError("q", (self._nq,), q.shape)
            for nm, v, size in (("dq", dq, self.n), ("x", x, nI),
                                ("dx", dx, nI), ("x_d", x_d, nI), ("dx_d", dx_d, nI),
                                ("ddx_d", ddx_d, nI)):  # fmt: skip
                if v.shape != (size,):
                    raise ShapeError(nm, (size,), v.shape)
        fz = self._fz
        if fz is not None and fz.nb is not None:  # its first kernel checks q, dq, x
            return self._step_compiled(t, q, dq, x, dx, x_d, dx_d, ddx_d)
        # one reduction in the common case; the exact test only if it overflows or is not finite
        if not math.isfinite(q @ q + dq @ dq + x @ x) and not (
            np.all(np.isfinite(q)) and np.all(np.isfinite(dq)) and np.all(np.isfinite(x))
        ):
            raise NonFiniteInput("q, dq or x")
        if fz is not None:
            return self._step_fused(t, q, dq, x, dx, x_d, dx_d, ddx_d)
        return self._step_generic(t, q, dq, x, dx, x_d, dx_d, ddx_d)

    def _step_trusted(self, t, q, dq, x, dx, x_d, dx_d, ddx_d) -> StepResult:
        """:meth:`step` without the input checks, for callers that guarantee float arrays of
        the right shapes with finite q, dq, x (the simulator: its state and its measurement
        are checked there). Same result."""
        fz = self._fz
        if fz is not None:
            if fz.nb is not None:
                return self._step_compiled(t, q, dq, x, dx, x_d, dx_d, ddx_d)
            return self._step_fused(t, q, dq, x, dx, x_d, dx_d, ddx_d)
        return self._step_generic(t, q, dq, x, dx, x_d, dx_d, ddx_d)

    # -- the compiled hot path (optional) --------------------------------------------------------
    def _step_compiled(self, t, q, dq, x, dx, x_d, dx_d, ddx_d) -> StepResult:
        """:meth:`_step_fused` with its arithmetic in the compiled kernels of
        :mod:`visadapt.controllers._kernels` (same quantities; the policies are called here in
        the same order). The regimes it does not cover (damped inverse, rank guard acting,
        sigma-modification, a non-finite regressor) run :meth:`_step_fused`."""
        B = self._fz.nb
        N, n = self.N, self.n
        est = self._est
        model, data = B.model, B.data
        pin.computeJointJacobians(model, data, q)
        z_hat = np.empty(N)
        sigma = _kernels.front(B.ints, B.consts, B.work,
                               pin.computeJointKinematicRegressor(model, data, B.ee, B.lwa),
                               B.oMi[B.ee].rotation, q, dq, x, x_d, est[B.p:], z_hat, B.rcond)
        rb = self.robust
        if sigma < 0.0:
            raise NonFiniteInput("q, dq or x")
        scal = B.scal
        if rb is not None:
            if self._thresholds is None:
                self._thresholds = rb.thresholds(float(np.linalg.svd(B.J, compute_uv=False)[-1]))
            guard_sigma = self._thresholds[1]
            if (rb.sigma_mod or (guard_sigma > 0 and sigma < guard_sigma)
                    or self._damping_function()(sigma)[0] != 0.0):  # fmt: skip
                return self._step_fused(t, q, dq, x, dx, x_d, dx_d, ddx_d)
            scal[1] = rb.rate_factor(t, x - x_d)
        if self.strict and sigma < self.rank_threshold:
            raise RankDeficientJacobian(sigma, self.rank_threshold)
        error = np.empty(2 * N)
        dq_r = np.empty(n)
        rates = np.empty(B.n_rates)
        kr = rates[B.p:]
        s = np.empty(n)
        torque = self.uses_dynamics
        ddq_r = np.empty(n) if torque else B.dummy
        middle = _kernels.middle
        if B.norm == 2:  # a normalisation of the caller's own: call it between the stages
            middle(B.ints, B.consts, B.work, 1, scal, dq, x, x_d, dx, dx_d, ddx_d, z_hat, error,
                   dq_r, kr, s, ddq_r)
            fz, fp = rb.normalisation(B.Y_star, B.Y_perp)
            scal[6], scal[7] = scal[1] * fz, scal[1] * fp
            middle(B.ints, B.consts, B.work, 2, scal, dq, x, x_d, dx, dx_d, ddx_d, z_hat, error,
                   dq_r, kr, s, ddq_r)
        else:
            middle(B.ints, B.consts, B.work, 0, scal, dq, x, x_d, dx, dx_d, ddx_d, z_hat, error,
                   dq_r, kr, s, ddq_r)
        if not torque:
            return StepResult(dq_r.copy(), rates, error, z_hat, sigma, s, dq_r, None, False)
        reg = pin.computeJointTorqueRegressor
        dm, dd = B.dyn_model, B.dyn_data
        if B.split:
            Y1 = reg(dm, dd, q, B.v1, ddq_r)
            Y2 = reg(dm, dd, q, B.v2, B.zero)
            Y3 = reg(dm, dd, q, B.zero, B.zero)
        else:
            Y1 = reg(dm, dd, q, B.v1, ddq_r)
            Y2 = Y3 = reg(dm, dd, q, B.v2, ddq_r)
        tau = np.empty(n)
        if not _kernels.torque(B.ints, B.consts, B.work, Y1, Y2, Y3, est[:B.p], s, kr, tau,
                               rates):
            return self._step_fused(t, q, dq, x, dx, x_d, dx_d, ddx_d)  # raises NonFiniteInput
        if B.fb_caller:
            self._fz.ref.J_hat = B.J.copy()
            tau += self._feedback(s, self._fz.ref)
        return StepResult(tau, rates, error, z_hat, sigma, s, dq_r, ddq_r, False)

    def _damping_function(self):
        """Robust mode: the damping function of the current thresholds (built once)."""
        thr = self._thresholds
        cache = self._damping
        if cache is None or cache[0] is not thr:
            cache = self._damping = (thr, self.robust.damping_fn(thr[0]))
        return cache[1]

    # -- the fused hot path ----------------------------------------------------------------------
    def _step_fused(self, t, q, dq, x, dx, x_d, dx_d, ddx_d) -> StepResult:
        """The same law as :meth:`_step_generic`, with every coefficient contracted with the
        estimates before it is formed (see :class:`_FusedConstants`); exact to rounding."""
        F = self._fz
        N, n, K = self.N, self.n, F.K
        alpha = F.alpha
        torque = self.uses_dynamics
        est = self._est
        A, JJ, dA = F.kin.fused(q, dq if torque else None)
        JA = JJ[:, :, :K]
        c = F.E @ est[F.p:]
        c += F.e0
        cz = c[:K]
        z_hat = A @ cz
        z_hat += c[F.K3]
        error = x - x_d
        mid = x + x_d
        mid *= 0.5
        mid2 = mid.reshape(N, 2)
        WW = F.WW
        Wt = WW[:, :, K:]
        np.multiply(mid2[:, :, None], cz, out=Wt)
        np.subtract(c[K:F.K3].reshape(2, K), Wt, out=Wt)  # rows of J*^: JA_k @ (cp_r - mid cz)
        J = np.matmul(Wt, JA.transpose(0, 2, 1)).reshape(2 * N, n)
        if self._thresholds is None and self.robust is not None:
            sigma0 = float(np.linalg.svd(J, compute_uv=False)[-1])
            self._thresholds = self.robust.thresholds(sigma0)

        # eq. 22 with the Gram matrix of J*^ (2N x 2N)
        dx_r = dx_d - alpha * error
        if N == 1:
            zrep = float(z_hat[0])
            v = dx_r * zrep
        else:
            zrep = z_hat.repeat(2)
            v = zrep * dx_r
        damping = self._damping_function() if self.robust is not None else None
        gi = gram_inverse(J, damping)
        sigma, lam = gi.sigma_min, gi.damping
        if self.strict and sigma < self.rank_threshold:
            raise RankDeficientJacobian(sigma, self.rank_threshold)
        y = gi.apply(v)
        dq_r = y @ J
        pair = None

        # kinematic adaptation, eqs. 30-31 (xi = dq_r) or 37-38 (xi = dq):
        # Y_z*^T e = CzY^T u and Y_perp^T e = CpY^T w with the (K,) and (2, K) vectors below
        if self.adapts_with_reference or dA is None:
            XJ = np.matmul(dq_r if self.adapts_with_reference else dq, JA)
        else:
            XJ = dA
        uw = F.uw
        u = uw[:K]
        if N == 1:
            c1 = float(error @ dx_r)
            np.multiply(A[0], c1, out=u)
            u += float(error @ mid) * XJ[0]
        else:
            E2 = error.reshape(N, 2)
            c1k = (E2 * dx_r.reshape(N, 2)).sum(axis=1)
            c1 = float(c1k.sum())
            np.matmul(c1k, A, out=u)
            u += (E2 * mid2).sum(axis=1) @ XJ
        np.matmul(error.reshape(N, 2).T, XJ, out=uw[K:F.K3].reshape(2, K))
        uw[F.K3] = c1  # multiplies the depth offsets of a_z
        kr = F.Gk @ uw  # [da_z, da_perp]
        rb = self.robust
        if rb is not None:
            f = rb.rate_factor(t, error)
            if getattr(rb, "y_ref_z", None) or getattr(rb, "y_ref_perp", None):
                # normalised gradient: needs |Y_z*|_F and |Y_perp|_F, so form the regressors
                a = A @ F.CzY
                a += F.bzY
                Y_star = (dx_r.reshape(N, 2)[:, :, None] * a[:, None, :]
                          + mid2[:, :, None] * (XJ @ F.CzY)[:, None, :]).reshape(2 * N, -1)
                Y_perp = (XJ @ F.CpY).reshape(2 * N, -1)
                fz, fp = rb.normalisation(Y_star, Y_perp)
                kr[:self.m1] *= f * fz
                kr[self.m1:] *= f * fp
            else:
                kr *= f
            if rb.sigma_mod:
                m1 = self.m1
                a_z, a_perp = est[self._sl_z], est[self._sl_perp]
                kr[:m1] += rb.leak(a_z, self.initial_estimates[self._sl_z])
                kr[m1:] += rb.leak(a_perp, self.initial_estimates[self._sl_perp])
            damp_sigma, guard_sigma = self._thresholds
            if guard_sigma > 0 and sigma < guard_sigma:
                dc = F.E @ kr
                dW = np.multiply(mid2[:, :, None], dc[:K])
                np.subtract(dc[K:F.K3].reshape(2, K), dW, out=dW)
                dJ_est = np.matmul(dW, JA.transpose(0, 2, 1)).reshape(2 * N, n)
                pair = singular_pair(J, gi)
                dsigma = float(pair[0] @ dJ_est @ pair[1])
                kr *= guard_factor(sigma, dsigma, guard_sigma, 0.5 * damp_sigma)

        s = dq - dq_r
        if not torque:
            return StepResult(dq_r.copy(), kr, error, z_hat, sigma, s, dq_r, None, lam > 0)

        # eq. 23 with the running estimate rates
        dc = F.E @ kr
        dcz = dc[:K]
        dmid2 = ((dx + dx_d) * 0.5).reshape(N, 2)
        dW = WW[:, :, :K]
        np.multiply(dmid2[:, :, None], cz, out=dW)
        np.subtract(dc[K:F.K3].reshape(2, K), dW, out=dW)
        dW -= mid2[:, :, None] * dcz
        dJ = np.matmul(WW, JJ.transpose(0, 2, 1)).reshape(2 * N, n)  # [dW | W] [JA | dJA]^T
        dz_hat = dA @ cz
        dz_hat += A @ dcz
        dz_hat += dc[F.K3]
        ddx_r = ddx_d - alpha * (dx - dx_d)
        if N == 1:
            v_dot = ddx_r * zrep
            v_dot += float(dz_hat[0]) * dx_r
        else:
            v_dot = zrep * ddx_r + dz_hat.repeat(2) * dx_r
        dJty = y @ dJ
        inner = v_dot - dJ @ dq_r
        inner -= J @ dJty
        if lam:  # d/dt (lambda^2) term of the damped inverse
            pair = pair or singular_pair(J, gi)
            dsigma = float(pair[0] @ dJ @ pair[1])
            inner -= (2.0 * lam * gi.damping_slope * dsigma) * y
        ddq_r = gi.apply(inner) @ J
        ddq_r += dJty
        Y_d, tau0 = self.dynamics._compute_trusted(q, dq, dq_r, ddq_r)
        a_d = est[:F.p]
        F.ref.J_hat = J
        tau = self._feedback(s, F.ref) + Y_d @ a_d  # eq. 28 / 35
        if tau0 is not None:  # user coordinates pi = T a + pi0: known torque Y pi0
            tau += tau0
        da_d = F.neg_Gamma_d @ (s @ Y_d)  # eq. 29 / 36
        if rb is not None and rb.sigma_mod:
            da_d = da_d + rb.leak(a_d, self.initial_estimates[self._sl_d])
        rates = np.concatenate((da_d, kr))
        return StepResult(tau, rates, error, z_hat, sigma, s, dq_r, ddq_r, lam > 0)

    # -- the generic path --------------------------------------------------------------------------
    def _step_generic(self, t, q, dq, x, dx, x_d, dx_d, ddx_d) -> StepResult:
        """The law from the :class:`~visadapt.regressors.image.ImageTerms` coefficients (any
        arm, any image regressor); the reference for :meth:`_step_fused`."""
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
        nu = None
        if self.posture_gain:  # null-space posture term k_n (q_rest - q), off by default
            nu = self.posture_gain * pin.difference(self._model, q, self.q_rest)
        ref = reference_velocity(J_hat, z_hat, dx_d, error, alpha, damping, nu)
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
        # posture: d/dt k_n (q_rest - q) = -k_n dq (1-DOF joints: exact also on SO(2))
        dnu = None if nu is None else -self.posture_gain * dq
        ddq_r = reference_acceleration(ref, dJ_hat, dz_hat, ddx_r, dnu)
        # one regressor evaluation; tau0 = Y pi0 is the known torque of user coordinates
        Y_d, tau0 = self.dynamics.compute_with_offset(q, dq, ref.dq_r, ddq_r)
        tau = self._feedback(s, ref) + Y_d @ a_d + tau0                # eq. 28 / 35
        da_d = -G["Gamma_d"] @ (Y_d.T @ s)                              # eq. 29 / 36
        if self.robust is not None and self.robust.sigma_mod:
            da_d = da_d + self.robust.leak(a_d, self.initial_estimates[self._sl_d])
        rates = np.concatenate([da_d, da_z, da_perp])
        return StepResult(tau, rates, error, z_hat, ref.sigma_min, s, ref.dq_r, ddq_r,
                          ref.damping > 0)


class _RefView:
    """What a subclass's ``_feedback(s, ref)`` reads on the fused path (``ref.J_hat``)."""

    __slots__ = ("J_hat",)

    def __init__(self):
        self.J_hat = None


class _FusedConstants:
    """Constants and buffers of :meth:`Controller._step_fused` (one per controller).

    ``E @ [a_z, a_perp] + e0`` gives the depth weights cz (K,), the image-row weights
    cp (2, K) and the depth offset (:meth:`ImageRegressor.fused_constants`); the adaptation
    laws read ``Gk @ [u; w; c]`` with ``Gk = blockdiag(-Gamma_z, Gamma_perp) E^T`` (the
    transposed regressors Y_z*^T and Y_perp^T contracted with the error first).
    """

    __slots__ = ("kin", "K", "K3", "E", "e0", "p", "alpha", "Gk", "neg_Gamma_d", "WW", "uw",
                 "ref", "CzY", "bzY", "CpY", "nb")

    @classmethod
    def build(cls, ctrl):
        image = ctrl.image
        get = getattr(image, "fused_constants", None)
        fc = get() if get is not None else None
        if fc is None or getattr(image.kin, "nv", None) != ctrl.n:
            return None
        self = cls()
        G = ctrl.G
        self.kin = image.kin
        self.K = K = fc["K"]
        self.K3 = 3 * K
        self.E = fc["E"]
        self.e0 = fc["e0"]
        self.p = ctrl.p
        self.alpha = G["alpha"]
        m1, m2 = ctrl.m1, ctrl.m2
        Gb = np.zeros((m1 + m2, m1 + m2))
        Gb[:m1, :m1] = -G["Gamma_z"]
        Gb[m1:, m1:] = G["Gamma_perp"]
        self.Gk = np.ascontiguousarray(Gb @ self.E.T)
        self.neg_Gamma_d = -G["Gamma_d"] if ctrl.uses_dynamics else None
        E = self.E  # the regressors themselves, for robust mode's normalised gradient
        self.CzY = np.ascontiguousarray(E[:K, :m1])
        self.bzY = E[3 * K, :m1].copy()
        self.CpY = np.ascontiguousarray(np.hstack([E[K:2 * K, m1:], E[2 * K:3 * K, m1:]]))
        self.WW = np.zeros((ctrl.N, 2, 2 * K))
        self.uw = np.zeros(3 * K + 1)
        self.ref = _RefView()
        self.nb = _CompiledState.build(ctrl, self) if _kernels.load() else None
        return self


class _CompiledState:
    """Packed constants and buffers of :meth:`Controller._step_compiled` (see
    :mod:`visadapt.controllers._kernels`); :meth:`build` returns None when unsupported."""

    @classmethod
    def build(cls, ctrl, F):
        from ..regressors.dynamic import _K_TWO_CALL, DynamicRegressor
        from .inverse_jacobian import InverseJacobianController
        from .robust import Robustness
        from .transpose_jacobian import TransposeJacobianController

        K = _kernels
        dyn = ctrl.dynamics
        if ctrl.uses_dynamics and type(dyn) is not DynamicRegressor:
            return None
        self = cls()
        kin = F.kin
        kz = kin._fz
        N, n, M, Kd = ctrl.N, ctrl.n, kin.M, F.K
        m1, m2, p = ctrl.m1, ctrl.m2, ctrl.p
        self.model, self.data, self.oMi = kin.model, kin.data, kin._oMi
        self.ee, self.lwa = kz["ee"], kz["lwa"]
        self.p, self.n_rates = p, p + m1 + m2
        self.rcond = 1e-6  # as gram_inverse
        flags = (1 if ctrl.uses_dynamics else 0) | (2 if ctrl.adapts_with_reference else 0)
        coords, fb, nf = 0, 0, 1
        Ecol, Erow, Ev = K.sparse_columns(F.E)
        G = ctrl.G

        def diagonal(M):
            return bool(np.array_equal(M, np.diag(np.diag(M))))

        consts = {"Ev": Ev, "e0": F.e0, "Gz": G["Gamma_z"], "Gp": G["Gamma_perp"],
                  "coef": kz["coef"], "alocal": kz["alocal"], "Kmat": np.zeros(1),
                  "K1": np.zeros(1), "negGd": np.zeros(1), "T": np.zeros(1), "pi0": np.zeros(1)}
        flags |= (16 if diagonal(G["Gamma_z"]) else 0) | (32 if diagonal(G["Gamma_perp"]) else 0)
        kept = np.zeros(1, dtype=np.int64)
        k1 = k2 = 0.5
        self.split = False
        if ctrl.uses_dynamics:
            self.dyn_model, self.dyn_data = dyn.model, dyn._data
            self.split = bool(dyn.split_gravity)
            k1 = 0.5 if self.split else _K_TWO_CALL
            flags |= (4 if self.split else 0) | (8 if dyn.has_offset else 0)
            coords = {"full": 0, "base": 1, "user": 2}[dyn.coordinates]
            nf = dyn.n_full
            if dyn.kept is not None:
                kept = dyn.kept
            if dyn.T is not None:
                consts["T"] = dyn.T
            if dyn.has_offset:
                consts["pi0"] = dyn.pi0
            consts["negGd"] = F.neg_Gamma_d
            flags |= 64 if diagonal(F.neg_Gamma_d) else 0
            # the kernel's feedback is the textbook eq. 28 / eq. 35 term; used only when the
            # law's own _feedback is checked to compute exactly that (else it is called)
            if isinstance(ctrl, InverseJacobianController):
                fb = 1 if cls._same_feedback(ctrl, 1) else 0
            elif isinstance(ctrl, TransposeJacobianController):
                fb = next((k for k in (2, 3) if cls._same_feedback(ctrl, k)), 0)
            consts["Kmat"], consts["K1"] = ctrl.G["K"], ctrl.G["K1"]
        self.fb_caller = ctrl.uses_dynamics and fb == 0
        rb = ctrl.robust
        norm = 0
        if rb is not None and (getattr(rb, "y_ref_z", None) or getattr(rb, "y_ref_perp", None)):
            norm = 2
            if type(rb).normalisation is Robustness.normalisation and cls._same_normalisation(rb):
                norm = 1
        self.norm = norm
        header = {K.H_N: N, K.H_n: n, K.H_M: M, K.H_K: Kd, K.H_m1: m1, K.H_m2: m2, K.H_p: p,
                  K.H_nf: nf, K.H_FLAGS: flags, K.H_COORDS: coords, K.H_FB: fb, K.H_NORM: norm}
        nb = n + N
        work = {"R": (nb, 3, 3), "V": (nb, M, 3), "axes": (n, 3), "JJ": (N, n, 2 * Kd),
                "A": (N, Kd), "dA": (N, Kd), "c": (3 * Kd + 1,), "mid": (2 * N,),
                "WW": (N, 2, 2 * Kd), "J": (2 * N, n), "G": (2 * N, 2 * N),
                "Ginv": (2 * N, 2 * N), "dx_r": (2 * N,), "y": (2 * N,), "XJ": (N, Kd),
                "uw": (3 * Kd + 1,), "Ys": (2 * N, m1), "Yp": (2 * N, m2),
                "dc": (3 * Kd + 1,), "dJ": (2 * N, n), "inner": (2 * N,), "dJty": (n,),
                "v1": (n,), "v2": (n,), "zero": (n,), "full": (n, nf), "Y": (n, max(p, 1)),
                "ys": (max(p, 1),), "tk": (m1 + m2,)}
        aptr, acol, rptr, rcol, bptr, bcol = K.active_columns(kz["coef"], n, N)
        lay = K.Layout(header, consts, work,
                       {"start": kz["start"], "kept": kept, "Ecol": Ecol, "Erow": Erow,
                        "aptr": aptr, "acol": acol, "rptr": rptr, "rcol": rcol, "bptr": bptr,
                        "bcol": bcol})
        self.ints, self.consts, self.work = lay.ints, lay.consts, lay.work
        self.J, self.G, self.Ginv = lay.view("J"), lay.view("G"), lay.view("Ginv")
        self.v1, self.v2, self.zero = lay.view("v1"), lay.view("v2"), lay.view("zero")
        self.Y_star, self.Y_perp = lay.view("Ys"), lay.view("Yp")
        self.scal = np.array([F.alpha, 1.0,
                              float(getattr(rb, "y_ref_z", None) or 0.0) if rb else 0.0,
                              float(getattr(rb, "y_ref_perp", None) or 0.0) if rb else 0.0,
                              k1, k2, 1.0, 1.0])
        self.dummy = np.zeros(n)
        self._warm_up(ctrl)
        return self

    def _warm_up(self, ctrl) -> None:
        """Call every kernel once with arrays of the run-time types, so that compiling (or
        loading from Numba's cache) happens here and not inside a control loop."""
        n, N = ctrl.n, ctrl.N
        q = pin.neutral(self.model)
        data = self.model.createData()
        pin.computeJointJacobians(self.model, data, q)
        Kr = pin.computeJointKinematicRegressor(self.model, data, self.ee, self.lwa)
        v, x = np.zeros(n), np.zeros(2 * N)
        est = np.zeros(self.n_rates)
        z_hat, rates, out = np.zeros(N), np.zeros(self.n_rates), np.zeros(n)
        work = self.work.copy()
        _kernels.front(self.ints, self.consts, work, Kr, data.oMi[self.ee].rotation, q, v, x,
                       x, est[self.p:], z_hat, self.rcond)
        _kernels.middle(self.ints, self.consts, work, 2, self.scal.copy(), v, x, x, x, x, x,
                        z_hat, x.copy(), out.copy(), rates[self.p:], out.copy(), out.copy())
        if ctrl.uses_dynamics:
            Y = pin.computeJointTorqueRegressor(self.dyn_model, self.dyn_model.createData(), q,
                                                v, v)
            _kernels.torque(self.ints, self.consts, work, Y, Y, Y, est[:self.p], v, rates[self.p:],
                            out.copy(), rates)

    @staticmethod
    def _same_feedback(ctrl, fb: int) -> bool:
        """Whether ``ctrl._feedback(s, ref)`` is ``-K s`` (fb 1), ``-J^T K1 J s`` (fb 2) or
        that minus ``D s``, ``D = K - K J^T (J K J^T)^-1 J K`` (fb 3, robust mode's
        null-space damping),
        checked on random samples: a law whose feedback is anything else keeps its own
        method, called from Python."""
        rng = np.random.default_rng(1)
        ref = _RefView()
        G = ctrl.G
        for _ in range(3):
            J = rng.standard_normal((2 * ctrl.N, ctrl.n))
            s = rng.standard_normal(ctrl.n)
            ref.J_hat = J
            want = np.asarray(ctrl._feedback(s, ref), dtype=float)
            if fb == 1:
                mine = -G["K"] @ s
            else:
                mine = -J.T @ (G["K1"] @ (J @ s))
                if fb == 3:  # the kernel's D s: the base class's formula, whatever ctrl overrides
                    from .transpose_jacobian import TransposeJacobianController as TJ

                    mine = mine - TJ._null_space_damping(ctrl, J, s)
            if want.shape != mine.shape or not np.allclose(
                    want, mine, rtol=1e-12, atol=1e-12 * max(1.0, float(np.abs(mine).max()))):
                return False
        return True

    @staticmethod
    def _same_normalisation(rb) -> bool:
        """Whether the kernel's normalised gradient reproduces ``rb.normalisation`` (checked
        on samples, so that a change of the policy cannot go unnoticed: then the caller's
        method is used)."""
        rng = np.random.default_rng(0)
        yz = float(getattr(rb, "y_ref_z", None) or 0.0)
        yp = float(getattr(rb, "y_ref_perp", None) or 0.0)
        for scale in (0.1, 1.0, 10.0):
            Ys = rng.standard_normal((2, 3)) * scale * max(yz, 1.0)
            Yp = rng.standard_normal((2, 4)) * scale * max(yp, 1.0)
            want = rb.normalisation(Ys, Yp)
            fz = 1.0 if not yz else 1.0 / (1.0 + float(np.sum(Ys * Ys)) / yz**2)
            fp = 1.0 if not yp else 1.0 / (1.0 + float(np.sum(Yp * Yp)) / yp**2)
            if abs(want[0] - fz) > 1e-14 * abs(fz) or abs(want[1] - fp) > 1e-14 * abs(fp):
                return False
        return True
