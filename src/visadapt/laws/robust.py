"""Robust mode: measures that keep J*^ well conditioned and the adaptation bounded.

Theorem 1 assumes J*^ keeps full row rank; with large initial errors or large adaptation
gains the kinematic estimates can drive J*^ towards rank loss within tens of milliseconds,
and q_r-dot = J*^+ z_hat x_r-dot explodes. Paper mode (``robust=None`` in the controllers)
runs the published laws unchanged; :class:`Robustness` adds, each switchable (proof status:
which step of Theorem 1's argument the measure keeps or leaves):

* gain ramp (``ramp_tau``, ``ramp_eps``): keeps the proof (growing gains add a term <= 0);
* damped pseudo-inverse (``damping_sigma``, ``damping_rel``): leaves
  V2-dot <= 0 (eq. 27 gains a bounded term) while active; eq. 23 stays exact;
* condition-number bound (``damping_cond``): as the damping, while active;
* noise dead zone (``noise_dead_zone``, ``rest_dead_zone`` at a held set-point): the classic
  dead-zone argument (a residual set);
* rank guard (``guard_sigma``, ``guard_rel``): leaves the V2 cross-term cancellation while
  active;
* normalised gradient (``y_ref_z``, ``y_ref_perp``): leaves the V2 cross-term cancellation
  (up to the factor);
* null-space damping (``null_space_damping``): keeps V1-dot <= 0;
* Gram-normalised transpose gain (``normalised_transpose``): keeps V1-dot <= 0
  and the transpose law's lower bound on K1;
* switching-sigma leakage (``leakage``): keeps V-dot <= 0 (zero inside the set the truth lies
  in, :mod:`visadapt.adaptation.leakage`);
* dynamic estimates' box (``inertial_tolerance``): projected onto the URDF's body scales about
  the initial estimate (:mod:`visadapt.adaptation.inertial_set`): keeps V1-dot <= 0 while the
  truth is in it (the projection theorem);
* gravity-only dynamic adaptation at rest (``rest_gravity``): V1-dot <= 0 outside a residual
  set of the noise's size while the reference rests, exact while it moves
  (:mod:`visadapt.adaptation.rest_gravity`);
* dead zone (``dead_zone``): a residual set, not 0;
* least-squares reference (``least_squares``, for 2N above the rank of J*^): outside
  Theorem 1 (which assumes full row rank);
* noise-bias correction (``noise_bias``): removes the image noise's mean from the kinematic
  rates (:mod:`visadapt.laws.noise_bias`): V2's cross terms cancel in expectation;
* joint-limit term (``limit_band``): a saturated limit-avoidance velocity in
  the null space of J*^ (:mod:`visadapt.laws.joint_limits`): keeps V1 and V2.

The kinematic law's servo lead (``servo_time_constant``, a declared property of the arm, not
a field here: :mod:`visadapt.laws.kinematic`) keeps Remark 2's assumption on a first-order
velocity servo.

The loop's own measures (latency compensation, image observer, torque stop, reference
governor) are options of the loop, not of the law: :class:`visadapt.runtime.options.LoopOptions`.

Each measure's derivation, the measurements behind its defaults and the commands that
reproduce them: ``docs/robust.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._numerics.jit import kernel
from .._numerics.linalg import mm, vm
from ..adaptation.modifications import gain_ramp
from ..errors import InvalidGain

#: lambda(0) / threshold of the damped inverse (:func:`damping`): 1, the damping's one scale is
#: its threshold. The damped gain ``sigma / (sigma^2 + lambda^2)`` is then at most
#: 1.258 / threshold (at sigma = 0.72 threshold): the inverse never acts with more than 1.26x
#: its gain at the threshold, and lambda and its slope vanish at the threshold (no jump).
LAMBDA_AT_ZERO = 1.0

#: singular values of J*^ below ``RANK_RCOND sigma_1`` are rank loss, not a direction: a stack
#: of points on one rigid body has its structurally zero directions at rounding level, about
#: ``sqrt(eps) sigma_1`` = 1.5e-8 sigma_1 through ``J J^T`` (:func:`least_squares_gram`), two
#: orders below the threshold; a real direction that weak is damped to nothing anyway
#: (``lambda = sigma_1 / damping_cond``).
RANK_RCOND = 1e-6


@dataclass(frozen=True)
class Robustness:
    """Robust-mode options (see module docstring). Zero/None disables a measure.

    Attributes:
        ramp_tau: gain-ramp time constant [s].
        ramp_eps: initial fraction of the adaptation gains.
        damping_sigma: sigma_min(J*^) below which the inverse is damped [px m/rad];
            None means relative: ``damping_rel`` times sigma_min at the first step.
        damping_rel: see damping_sigma.
        damping_cond: with a relative threshold, directions of J*^ weaker than
            ``sigma_max / damping_cond`` at the start are damped too (a bound on the
            condition number the inverse acts with; 0: off).
        noise_dead_zone: the kinematic adaptation's dead zone is at least this multiple of
            the noise norm (sqrt(2N) sigma) of the image point the law steps on, as the image
            observer estimates it, for any J*^ (0: off).
        rest_dead_zone: the same multiple while the reference rests (``dx_d = ddx_d = 0``, a
            held set-point), when it is larger: the regressors' only excitation is then the
            error, and the zone keeps the share of the noise bias it passes at 0.05 % on one
            point instead of 6.5 % (``docs/robust.md``, "Noise dead zone"; 0: as
            ``noise_dead_zone``; ``noise_dead_zone`` 0 turns both off).
        guard_sigma: sigma below which the rank guard acts (None: ``guard_rel`` x initial).
        guard_rel: see guard_sigma.
        leakage: switching-sigma leakage, coordinate by coordinate, zero inside the set the
            truth lies in (:mod:`visadapt.adaptation.leakage`: the declared parameter box for
            a_z, a_z_perp, for a_d the ``inertial_tolerance`` box within the physical bounds;
            no set, no leakage), sigma0 = the image gain alpha [1/s] beyond twice the set.
        dead_zone: image-error norm below which adaptation stops [px] (0: off): an explicit
            zone for a loop with no noise estimate (the observer runs only for a camera slower
            than the loop), where the noise dead zone is off.
        y_ref_z, y_ref_perp: reference norms |Y_z*|_F, |Y_perp|_F of the normalised gradient
            (None: off); :func:`visadapt.laws.tuning.scaled_gains` reports them.
        null_space_damping: transpose-Jacobian law only: add -D s, D = K - J^T (J K^-1 J^T)^-1
            J (n > 2N): K on the dynamically consistent null space of J*^, which keeps the V1
            argument (:func:`visadapt.laws.torque.null_space_damping`).
        normalised_transpose: transpose-Jacobian law: eq. 35's K1 from J*^'s Gram matrix,
            ``(J*^ K^-1 J*^T)^+`` at every step, the bandwidth omega_k in every direction
            J*^ sees (:func:`visadapt.laws.torque.normalised_transpose_feedback`), which
            assumes K sized from the inertia, K = omega_k M(q0) (the scaled gains,
            :func:`visadapt.laws.tuning.scaled_gains`); False: the gains' scalar K1 (and with
            the scaled gains the Gamma_d share, :func:`visadapt.laws.tuning.per_law_gains`),
            e.g. with the paper's K = 40 I.
        least_squares: the damped least-squares reference ``dq_r = J*^T (J*^ J*^T +
            lambda^2 I)^-1 z_hat dx_r`` (:func:`least_squares_gram`) instead of eq. 22, for 2N
            above the rank of J*^ (outside Theorem 1, which assumes full row rank; the damping
            thresholds and the rank guard are then off: the inverse's own damping replaces
            them, ``lambda = sigma_1(J*^) / damping_cond``, :attr:`ls_damping`). Set by the
            scenarios when :func:`visadapt.laws.feature_rank.needs_least_squares`.
        noise_bias: subtract the image noise's bias (the observer's noise estimate) from the
            kinematic rates (:mod:`visadapt.laws.noise_bias`).
        limit_band: fraction of each joint's range, inside each URDF limit, where the
            joint-limit term acts (0: off), in [0, 0.5); its rate is the image gain alpha
            (:mod:`visadapt.laws.joint_limits`).
        inertial_tolerance: the true inertial parameters are within this fraction of each
            body's URDF scale (mass, mass x radius, 2 x mass x radius^2) of the initial dynamic
            estimate; the dynamic estimates are projected onto that box within the physical
            bounds after each Euler step, and it is the switching leakage's dynamic set
            (:mod:`visadapt.adaptation.inertial_set`; base and full coordinates; 0: off, the
            physical bounds alone).
        rest_gravity: torque laws: while the reference rests (``dx_d = ddx_d = 0``) the
            dynamic estimates adapt on the gravity regressor only, ``da_d = -Gamma_d
            Y_g(q)^T s``, the torque unchanged (:mod:`visadapt.adaptation.rest_gravity`).
    """

    ramp_tau: float = 2.0
    ramp_eps: float = 0.05
    damping_sigma: float | None = None
    damping_rel: float = 0.05
    guard_sigma: float | None = None
    guard_rel: float = 0.3
    leakage: bool = True
    dead_zone: float = 0.0
    y_ref_z: float | None = None
    y_ref_perp: float | None = None
    null_space_damping: bool = True
    normalised_transpose: bool = True
    damping_cond: float = 30.0
    noise_dead_zone: float = 1.5
    rest_dead_zone: float = 2.5
    least_squares: bool = False
    noise_bias: bool = False
    limit_band: float = 0.1
    inertial_tolerance: float = 1.0
    rest_gravity: bool = True

    def __post_init__(self):
        """Validate every field (:class:`~visadapt.errors.InvalidGain` names the bad one)."""
        optional = ("damping_sigma", "guard_sigma", "y_ref_z", "y_ref_perp")
        for name in ("ramp_tau", "ramp_eps", "damping_rel", "guard_rel", "dead_zone",
                     "damping_cond", "noise_dead_zone", "limit_band",
                     "inertial_tolerance", "rest_dead_zone") + optional:
            value = getattr(self, name)
            if value is None and name in optional:
                continue
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise InvalidGain(name, f"must be a number, got {value!r}") from None
            if not math.isfinite(number) or number < 0 or (name in ("y_ref_z", "y_ref_perp")
                                                           and number == 0):
                raise InvalidGain(name, f"must be a finite number >= 0 (> 0 for y_ref), got {value!r}")
        if self.least_squares and not float(self.damping_cond) > 1.0:
            raise InvalidGain("damping_cond", "the least-squares reference's damping is "
                              f"sigma_1 / damping_cond: must be > 1, got {self.damping_cond!r}")
        if not 0.0 < float(self.ramp_eps) <= 1.0:
            raise InvalidGain("ramp_eps", f"must be in (0, 1], got {self.ramp_eps!r}")
        if not float(self.limit_band) < 0.5:
            raise InvalidGain("limit_band", f"must be in [0, 0.5), got {self.limit_band!r}")
        for name in ("null_space_damping", "normalised_transpose", "least_squares", "noise_bias",
                     "leakage", "rest_gravity"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidGain(name, f"must be True or False, got {getattr(self, name)!r}")

    def noise_zone_factor(self, at_rest: bool = False) -> float:
        """The noise dead zone's multiple of the noise norm: ``noise_dead_zone``, or while the
        reference rests the larger ``rest_dead_zone`` (0 when ``noise_dead_zone`` is 0). The
        zone is ``max(dead_zone, factor x sqrt(2N) x noise_px)`` [px], noise_px the observer's
        noise estimate (:meth:`visadapt.laws.controller.Controller.dead_zone`)."""
        factor = float(self.noise_dead_zone)
        return max(factor, float(self.rest_dead_zone)) if at_rest and factor > 0 else factor

    def ramp(self, t: float) -> float:
        """Gain factor in [eps, 1] at time t [s] since the start (:meth:`Controller.start`):
        :func:`gain_ramp`."""
        return gain_ramp(t, float(self.ramp_tau or 0.0), float(self.ramp_eps))

    def thresholds(self, sigma0: float, sigma_max0: float = 0.0) -> tuple[float, float]:
        """(damping threshold, guard threshold) [px m/rad] given sigma_min(J*^) and
        sigma_max(J*^) at the start: the damping threshold is ``damping_sigma`` if set, else
        the larger of ``damping_rel sigma0`` and ``sigma_max0 / damping_cond``."""
        d = self.rank_loss_threshold(sigma0)
        if self.damping_sigma is None and self.damping_cond > 0:
            d = max(d, float(sigma_max0) / float(self.damping_cond))
        g = self.guard_sigma if self.guard_sigma is not None else self.guard_rel * sigma0
        return float(d), float(g)

    def rank_loss_threshold(self, sigma0: float) -> float:
        """The damping threshold without the condition-number bound [px m/rad]
        (``damping_sigma``, or ``damping_rel sigma0``): damping below it means J*^ lost rank
        since the start, damping above it is the bound's deliberate regularisation."""
        return float(self.damping_sigma if self.damping_sigma is not None
                     else self.damping_rel * sigma0)

    @property
    def ls_damping(self) -> float:
        """The least-squares reference's ``lambda / sigma_1(J*^)``: ``1 / damping_cond``, the
        condition-number bound's own scale (directions weaker than ``sigma_1 / damping_cond``
        are damped, as the bound damps them for a wide J*^; 0 when the bound is off)."""
        return 1.0 / float(self.damping_cond) if self.damping_cond > 0 else 0.0

    @property
    def needs_start(self) -> bool:
        """Whether a threshold is relative to sigma_min at the start (then the controller
        must be started before it steps)."""
        return self.damping_sigma is None or self.guard_sigma is None


def start_thresholds(rb: Robustness, J0: np.ndarray, wide: bool):
    """``((damping, guard) thresholds, rank-loss threshold)`` [px m/rad] from J*^ at the
    start (``wide``: 2N <= n, where the condition-number bound applies; it acts when the
    damping threshold exceeds the rank-loss one)."""
    sv = np.linalg.svd(J0, compute_uv=False)
    smin, smax = float(sv[-1]), float(sv[0])
    return rb.thresholds(smin, smax if wide else 0.0), rb.rank_loss_threshold(smin)


# -- the measures themselves: kernels (plain numpy here, compiled by visadapt._numerics.jit) ----------


@kernel
def damping(sigma: float, threshold: float, lam_max: float):
    """Damping ``lambda(sigma) = lam_max (1 - (sigma/threshold)^2)^2`` below ``threshold``
    (0 above it, or when ``threshold <= 0``: paper mode), and ``d lambda / d sigma``."""
    if threshold <= 0.0 or sigma >= threshold:
        return 0.0, 0.0
    u = 1.0 - (sigma / threshold) ** 2
    return lam_max * u * u, lam_max * 2.0 * u * (-2.0 * sigma / threshold**2)


@kernel
def guard_factor(sigma: float, dsigma_from_rates: float, guard_sigma: float,
                 floor: float) -> float:
    """Rank guard: smooth factor in [0, 1] on the kinematic rates, 1 unless
    ``sigma < guard_sigma`` and the rates push sigma_min(J*^) down (``dsigma_from_rates < 0``
    [px m/(rad s)]); 0 at ``floor``. Off when ``guard_sigma <= floor``."""
    if dsigma_from_rates >= 0 or sigma >= guard_sigma or guard_sigma <= floor:
        return 1.0
    u = min(max((sigma - floor) / (guard_sigma - floor), 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


# -- the least-squares reference (``least_squares``: 2N above the rank of J*^) ---------------


@kernel
def least_squares_inverse(J, rcond, ls_damping):
    """``(J^dagger (n, 2N), smallest kept singular value)`` of any J (2N, n):
    ``V diag(sigma_i / (sigma_i^2 + lambda^2)) U^T`` over ``sigma_i > rcond sigma_1``,
    ``lambda = ls_damping sigma_1`` (SVD: rank-revealing; an exactly rank-deficient J loses its
    zero directions, never divides by them). ``dq = J^dagger w`` minimises ``|J dq - w|``;
    ``J J^dagger`` is the projector onto the range of J (up to the damping). The baselines'
    least-squares reference; the controllers' is :func:`least_squares_gram`."""
    U, S, Vt = np.linalg.svd(J, full_matrices=False)
    if S.shape[0] == 0 or not S[0] > 0.0:
        return np.zeros((J.shape[1], J.shape[0])), 0.0
    keep = S > rcond * S[0]
    lam2 = (ls_damping * S[0]) ** 2
    inv = np.where(keep, S / (S * S + lam2), 0.0)
    return mm(Vt.T * inv, U.T), float(S[keep][-1])


@kernel
def least_squares_gram(J, ls_damping, rcond):
    """The least-squares reference of any J (2N, n), tall or rank deficient: ``(J_r, G, ...)``
    with ``G = (J_r J_r^T + lambda^2 I)^-1``, ``lambda = ls_damping sigma_1(J)``.

    J_r is J without its directions of singular value below ``rcond sigma_1``: for a stack of
    points on one rigid body those are exactly zero (rank(J*^) <= 6) and J carries them only
    at rounding level (about 1e-13 sigma_1, fourteen orders below the threshold in sigma^2), so
    J_r = J to rounding and nothing depends on which side of the threshold rounding falls.
    ``J_r^T G`` is the damped least-squares inverse, ``sigma / (sigma^2 + lambda^2)`` on each
    kept direction and exactly nothing on the others. ``J_r J_r^T + lambda^2 I`` is regular
    (condition number at most ``1 + 1 / ls_damping^2``), so along a motion that keeps the rank
    (the rigid-body structure keeps it) G is smooth and eq. 23's formula
    (:func:`~visadapt.laws.reference.reference_acceleration`, ``dG = -G (dJ J^T + J dJ^T +
    2 lambda lambda' I) G``) is the reference's exact rate; lambda follows sigma_1, whose rate
    is ``u_1^T dJ v_1``.

    Returns:
        ``(J_r, G, sigma, lam, slope, u, v)``: sigma the smallest kept singular value (a
        diagnostic), lam [px m/rad], ``slope = d lambda / d sigma_1 = ls_damping``, (u, v) the
        top singular pair; the rest as :func:`~visadapt.laws.reference.gram_inverse`.
    """
    w, V = np.linalg.eigh(mm(J, J.T))
    rows, top = w.shape[0], w[-1]
    u = np.ascontiguousarray(V[:, -1])
    if not top > 0.0:  # J = 0: no reference
        return J.copy(), np.zeros((rows, rows)), 0.0, 0.0, 0.0, u, np.zeros(J.shape[1])
    Jr = J.copy()
    kept = top
    for i in range(rows):
        if w[i] > rcond * rcond * top:
            kept = min(kept, w[i])
        else:  # J_r = J - V_i (V_i^T J): this direction removed
            Vi = np.ascontiguousarray(V[:, i])
            c = vm(Vi, Jr)
            for k in range(rows):
                for j in range(J.shape[1]):
                    Jr[k, j] -= Vi[k] * c[j]
            w[i] = 0.0
    sigma_1 = math.sqrt(top)
    lam = ls_damping * sigma_1
    G = mm(V / (w + lam * lam), V.T)
    v = vm(u, Jr) / sigma_1  # J_r v_1 = sigma_1 u_1
    return Jr, G, math.sqrt(kept), lam, ls_damping, u, v
