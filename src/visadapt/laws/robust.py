"""Robust mode: measures that keep J*^ well conditioned and the adaptation bounded.

The paper's Theorem 1 assumes J*^ keeps full row rank; with large initial errors or large
adaptation gains the kinematic estimates can drive J*^ towards rank loss within tens of
milliseconds, and q_r-dot = J*^+ z_hat x_r-dot explodes. Paper mode (``robust=None`` in the
controllers) runs the published laws unchanged; :class:`Robustness` adds, each switchable:

* **gain ramp** ``Gamma(t) = Gamma (eps + (1 - eps)(1 - exp(-t/tau)))``: growing gains keep
  the Lyapunov argument (the extra term 1/2 Da^T d/dt(Gamma^-1) Da is <= 0) and stop the
  large initial error from slamming the estimates.
* **damped pseudo-inverse** below ``damping_sigma``: ``A^T (A A^T + lambda^2)^-1`` with
  ``lambda = lambda_max (1 - (sigma/sigma_0)^2)^2`` (C^1 in sigma). While active, J*^ dq_r
  no longer equals z_hat x_r-dot exactly, so eq. 27 holds with an extra bounded term: the
  proof covers the undamped region only. eq. 23 stays exact (the rate of lambda is included).
* **condition-number bound** (``damping_cond`` = 30): with relative thresholds the damping
  threshold is at least ``sigma_max / damping_cond`` of J*^ at the start, so a direction
  30 x weaker than the strongest is damped from the start. A one-point arm's J*^ (2 x n) has
  a condition number of 1.2-1.9 and never reaches it; a multi-point marker seen from afar
  does: the Panda with three points 15 cm apart at 2.2 m has sigma = 932 ... 10.8 (the
  marker's scale mode, the points contracting to their centroid), and pixel noise through
  the undamped inverse (about 2 rad/s of joint speed per pixel in that direction) ended its
  torque laws at the torque stop. Outside the proof while active (as the damping is); with
  the transpose law it also regularises the null-space damping (``mu``), which then reaches
  that direction. Measured (3-point Panda, `visadapt envelope --robot panda --features 3`,
  64 grid cells): 37 / 10 / 47 passed before the bound, 63 / 64 / 62 with it and the noise
  dead zone below. In a sweep of absolute thresholds (``damping_sigma`` 20 / 40 / 80 px m/rad
  at 30 Hz / 2 frames / 1 px, before the observer's bias state) 30-40 was best: 20 left the
  transpose law noisy, 80 (condition 12) cost every law. Only for a wide J*^ (2N <= n):
  with more image rows than joints (a 4-point
  marker on a 6- or 7-joint arm, least squares, outside Theorem 1) it damped well-observed
  noise-free pose tasks (UR5, 4 points: kinematic law 0.249 -> 0.386 px), so it is off there.
* **noise dead zone** (``noise_dead_zone`` = 1.5, only while the condition-number bound
  acts): pixel noise biases the depth adaptation (``Y_z(q, x_r-dot)^T Delta x`` holds
  ``-alpha |Delta x|^2``, whose mean under noise is ``-alpha (|e|^2 + 2 sigma^2)`` per point),
  so the depth estimates drift steadily; along a weak direction that drift collapsed
  sigma_min(J*^) (3-point Panda, 30 Hz / 2 frames / 1 px / 5 % dropouts: 10.6 -> 0.55 px
  m/rad over 100 s, then the torque stop). The image observer estimates the noise from its
  innovations (``r = (1 - L) c0 - c1``, :class:`visadapt.runtime.prediction.Prediction`)
  and the dead zone on |Delta x| becomes ``noise_dead_zone x sqrt(2N) x`` the noise of the
  observer's point. The classic dead-zone argument: outside the zone the error dominates the
  disturbance and V decreases; inside, adaptation stops (the estimates stay bounded) and the
  error converges to a residual set of the zone's size. Off for well-conditioned J*^ (one
  point), where the same drift is harmless. It costs accuracy inside the zone (3-point
  Panda, inverse-Jacobian, 30 Hz / 2 frames / 1 px, 20 s: 1.33 -> 2.56 px stacked, 0.77 ->
  1.48 px per point, within the 3 px threshold); a factor of 1.0 (or 0.7) let that law's
  120 s run abort at the torque stop, 1.5 keeps all three laws bounded.
* **rank guard**: below ``guard_sigma`` the kinematic rates are scaled down smoothly when
  they would decrease sigma_min(J*^) further. A state-dependent scaling of Gamma; the
  cross-term cancellation of V2 then fails only while the guard acts.
* **normalised gradient**: the kinematic rates are divided by ``1 + |Y|_F^2 / Y_ref^2``
  with Y_ref the regressor norm the gains were scaled at; the adaptation bandwidth then stays
  below sqrt(kappa) alpha however fast the image moves (large initial errors make |Y| and
  Delta x large together). The V2 cross terms then cancel only up to the factor: outside the
  proof, chosen by measurement (sweeps).
* **null-space damping** (transpose-Jacobian law, n > 2N): ``-D s`` with
  ``D = K - K J^T (J K J^T)^-1 J K``; eq. 35's feedback acts only in the row space of J*^,
  so the rest of s was undamped. Proof-preserving (V1-dot stays -s^T(...)s <= 0).
* **sigma-modification** (leakage towards the initial estimate, all laws) and a **dead
  zone** on |Delta x| (the kinematic laws): classic robustness to noise and unmodelled dynamics; off by default. Both
  trade exact convergence for boundedness (errors converge to a residual set).
* **latency compensation** (``predict_image``, on; applied by the loop,
  :class:`visadapt.sim.loop.Prediction`, and only when the camera is not ideal: with
  the ideal sensor nothing changes). A real camera's frame is ``latency + hold`` old while
  the joint encoders are current. Each frame is moved forward by the estimated image motion
  since its capture, ``x = x_c + sum T (J*^ dq)_i / z_hat_i`` over the instants since
  capture, and the image velocity handed to the law is ``(J*^ dq)_i / z_hat_i`` (current and
  noise-free) instead of a difference of old, noisy frames (a sensor that delivers the true
  velocity keeps it: with the paper's estimates the substitution made the inverse-Jacobian
  law abort under 1 px noise). Theorem 1 assumes x and x-dot
  measured now: with exact estimates the compensation restores that exactly (the
  compensated x is x(t) and J*^ dq / z_hat is x-dot), so the argument holds as published;
  with estimation errors the substitution error is bounded by ``|Delta J*| |dq| x age`` and
  vanishes as the estimates converge, i.e. a bounded, decaying perturbation of eqs. 27 and 33
  (the proof covers the perturbation-free case; boundedness under it is by measurement,
  ``visadapt envelope``). Frames lost at random or in a burst are bridged the same way
  (adaptation pauses: the rates are zeroed, which is Gamma = 0 for that instant, so V-dot
  keeps its sign). Measured (Panda, robust, 20 s, difference velocity): 15 Hz / 2 frames /
  1 px went from a joint-speed abort (inverse-Jacobian, all three laws) to 1.39 px RMS.
* **image observer** (``observer_tau`` = 0.05 s, 0 = off): with latency compensation the
  point is predicted every instant (``x += T dx_hat``) and a new frame corrects it by
  ``L = 1 - exp(-gap / observer_tau)`` times the difference, gap the time since the previous
  frame (the same bandwidth, about 1/observer_tau, at any camera rate; pixel noise averaged
  over about (2 - L)/L frames: L = 0.74 at 15 Hz, 0.15 at 120 Hz). Only for a camera slower
  than the control loop: with a frame at every instant its model bias cost more than it
  saved (paper case, kinematic law, dead zone, 1 px noise: 0.53 -> 2.56 px RMS). Outside the proof (x is
  replaced by an estimate whose error is the filtered noise plus the prediction's model
  error); chosen by measurement: Panda, inverse-Jacobian, 15 Hz / 3 frames / 2 px went from
  6.43 px to 1.98 px RMS with a fixed L = 0.4 (30 Hz / 1 frame / 0.5 px: 0.50 -> 0.59 px).
  With ``observer_bias`` (on) it has a second state, the error of the model image velocity
  ``J*^ dq / z_hat`` (estimation errors make it miss part of the true motion, and the
  filtered point then lags by about that error times observer_tau), learnt from the frames
  over ``BIAS_TAU`` = 0.5 s: the lag of a steady error vanishes. Outside the proof like the
  observer itself; with exact estimates the error is zero and the state stays at the
  filtered noise. Measured: the noise-free latency cells, where the lag is all the error
  (xArm7, transpose-Jacobian, 30 Hz / 3 frames: 1.12 -> 0.92 px).
* **torque stop** (``torque_stop`` = 10): a commanded torque above 10 x its effort limit
  ends the run (status ``aborted: commanded torque ...``): the plant already clips and flags
  everything above 1 x, this stops a runaway command from growing (measured before: 1e8-1e15
  x the limit before the joint-speed abort). A safety stop, not a control law: it changes
  nothing while the commands stay below it.
* **Gamma_d bounded on light or barely excited parameters** (gain sizing, not an option
  here: :func:`visadapt.laws.tuning.dynamic_adaptation_gain` bounds every parameter
  at the typical state and at one moving state per joint). Theorem 1 holds for any
  constant positive definite Gamma_d, so the argument is untouched; it removes the huge
  gains (UR5 wrist inertia: 1.7e7) through which camera noise ran the estimates away. A
  parameter that none of those states excites is capped at ``GAIN_SPREAD`` (1e4) x the
  median parameter's gain, both normalised by the squared physical bound of the parameter
  (Z1, ``link03.Ixx``: 2.2e7 -> 6e4; its 120 s torque-law runs then stay bounded).
* **reference governor** (``governor``, off by default; 0.9 turns it on: torque laws, arms
  with finite effort limits; :mod:`visadapt.sim.governor`): when the command,
  low-passed over 0.05 s (noise spikes pass), passes ``governor`` times its limit, the
  desired trajectory is time-scaled, ``x_d(theta(t))`` with ``d theta/dt = r`` aiming at 0
  as the command reaches the limit (time constant 0.2 s: braking harder would itself need
  torque) and recovering over 1 s; the reference slows down instead of winding up, and
  resumes where it stopped. Theorem 1 holds for any bounded C^2 reference, which
  ``x_d(theta(t))`` is (its derivatives ``r x_d'`` and ``r^2 x_d'' + r' x_d'`` are handed to
  the law exactly), so the argument is unchanged while the torque is not clipped; with the
  commands below ``governor`` x the limits ``r`` = 1 and the reference is the published
  one, bit for bit. The clipping itself stays outside the proof; the governor shortens it by
  removing the reference-driven part of the demand, and cannot help where the pose's
  gravity alone exceeds the limits. Measured (inverse-Jacobian, 30 Hz / 1 frame / 0.5 px,
  20 s): xArm7 at 40 % of its limits, saturated instants 347 -> 252, RMS 0.51 -> 0.40 px;
  UR5 at 25 %, 881 -> 1116, 0.36 -> 0.47 px (gravity-limited poses: the slowed reference
  lingers where the shoulder's gravity load is at the limit); UR5 at 22 % aborts either
  way (1.8 s, 2.2 s with it). Mixed, hence off by default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._numerics.jit import kernel
from .._numerics.linalg import gevm, mm, vm
from ..adaptation.modifications import gain_ramp
from ..errors import InvalidGain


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
        noise_dead_zone: while the condition-number bound acts, the kinematic adaptation's
            dead zone is at least this multiple of the noise norm of the image point the law
            steps on, as the image observer estimates it (0: off).
        damping_max: lambda at sigma = 0, as a fraction of the damping threshold.
        guard_sigma: sigma below which the rank guard acts (None: ``guard_rel`` x initial).
        guard_rel: see guard_sigma.
        sigma_mod: leakage rate of sigma-modification [1/s] (0: off).
        dead_zone: image-error norm below which adaptation stops [px] (0: off).
        y_ref_z, y_ref_perp: reference norms |Y_z*|_F, |Y_perp|_F of the normalised gradient
            (None: off); :func:`visadapt.laws.tuning.scaled_gains` reports them.
        null_space_damping: transpose-Jacobian law only: add -D s, D = K - K J^T (J K J^T)^-1
            J K (n > 2N), which keeps the V1 argument (see TransposeJacobianController).
        predict_image: latency compensation of every camera frame and the model image
            velocity (applied by the simulator's loop; a real servo loop does the same).
        observer_tau: time constant of the image observer [s] (0: off).
        torque_stop: the run aborts when a commanded torque exceeds this multiple of its
            effort limit (torque laws, arms with finite limits; 0: off).
        governor: command / effort-limit ratio in [0, 1) above which the reference slows
            (reference governor, torque laws with finite limits; 0: off, the default).
        observer_bias: the image observer also learns the model's image-velocity error
            (:class:`visadapt.runtime.prediction.Prediction`, ``bias``).
        least_squares: the damped least-squares reference ``dq_r = J*^T (J*^ J*^T +
            lambda^2 I)^-1 z_hat dx_r`` (:func:`least_squares_gram`) instead of eq. 22, for 2N
            above the rank of J*^ (outside Theorem 1, which assumes full row rank; the damping
            thresholds and the rank guard are then off: the inverse's own damping replaces
            them). Set by the scenarios when
            :func:`visadapt.laws.feature_rank.needs_least_squares`.
        ls_damping: lambda / sigma_1(J*^) of the least-squares reference, in (0, 1).
        ls_rcond: singular values below ``ls_rcond sigma_1`` do not count as the reported
            sigma_min (a diagnostic: the inverse has no threshold), in (0, 1).
    """

    ramp_tau: float = 2.0
    ramp_eps: float = 0.05
    damping_sigma: float | None = None
    damping_rel: float = 0.05
    damping_max: float = 1.0
    guard_sigma: float | None = None
    guard_rel: float = 0.3
    sigma_mod: float = 0.0
    dead_zone: float = 0.0
    y_ref_z: float | None = None
    y_ref_perp: float | None = None
    null_space_damping: bool = True
    predict_image: bool = True
    observer_tau: float = 0.05
    torque_stop: float = 10.0
    governor: float = 0.0
    observer_bias: bool = True
    damping_cond: float = 30.0
    noise_dead_zone: float = 1.5
    least_squares: bool = False
    ls_rcond: float = 1e-6
    ls_damping: float = 1e-3

    def __post_init__(self):
        """Validate every field (:class:`~visadapt.errors.InvalidGain` names the bad one)."""
        optional = ("damping_sigma", "guard_sigma", "y_ref_z", "y_ref_perp")
        for name in ("ramp_tau", "ramp_eps", "damping_rel", "damping_max", "guard_rel", "sigma_mod",
                     "dead_zone", "observer_tau", "torque_stop", "governor",
                     "damping_cond", "noise_dead_zone", "ls_rcond", "ls_damping") + optional:
            value = getattr(self, name)
            if value is None and name in optional:
                continue
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise InvalidGain(name, f"must be a number, got {value!r}") from None
            if not math.isfinite(v) or v < 0 or (name in ("y_ref_z", "y_ref_perp") and v == 0):
                raise InvalidGain(name, f"must be a finite number >= 0 (> 0 for y_ref), got {value!r}")
        if not float(self.governor) < 1.0:
            raise InvalidGain("governor", f"must be in [0, 1) (0: off), got {self.governor!r}")
        for name in ("ls_rcond", "ls_damping"):
            if not 0.0 < float(getattr(self, name)) < 1.0:
                raise InvalidGain(name, f"must be in (0, 1), got {getattr(self, name)!r}")
        if not 0.0 < float(self.ramp_eps) <= 1.0:
            raise InvalidGain("ramp_eps", f"must be in (0, 1], got {self.ramp_eps!r}")
        for name in ("null_space_damping", "predict_image", "observer_bias", "least_squares"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidGain(name, f"must be True or False, got {getattr(self, name)!r}")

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
def least_squares_inverse(J, rcond, damping):
    """``(J^dagger (n, 2N), smallest kept singular value)`` of any J (2N, n):
    ``V diag(sigma_i / (sigma_i^2 + lambda^2)) U^T`` over ``sigma_i > rcond sigma_1``,
    ``lambda = damping sigma_1`` (SVD: rank-revealing; an exactly rank-deficient J loses its
    zero directions, never divides by them). ``dq = J^dagger w`` minimises ``|J dq - w|``;
    ``J J^dagger`` is the projector onto the range of J (up to the damping). The baselines'
    least-squares reference; the controllers' is :func:`least_squares_gram`."""
    U, S, Vt = np.linalg.svd(J, full_matrices=False)
    if S.shape[0] == 0 or not S[0] > 0.0:
        return np.zeros((J.shape[1], J.shape[0])), 0.0
    keep = S > rcond * S[0]
    lam2 = (damping * S[0]) ** 2
    inv = np.where(keep, S / (S * S + lam2), 0.0)
    return mm(Vt.T * inv, U.T), float(S[keep][-1])


@kernel
def least_squares_gram(J, damping, rcond):
    """The least-squares reference of any J (2N, n), tall or rank deficient: ``(J_r, G, ...)``
    with ``G = (J_r J_r^T + lambda^2 I)^-1``, ``lambda = damping sigma_1(J)``.

    J_r is J without its directions of singular value below ``rcond sigma_1``: for a stack of
    points on one rigid body those are exactly zero (rank(J*^) <= 6) and J carries them only
    at rounding level (about 1e-13 sigma_1, fourteen orders below the threshold in sigma^2), so
    J_r = J to rounding and nothing depends on which side of the threshold rounding falls.
    ``J_r^T G`` is the damped least-squares inverse, ``sigma / (sigma^2 + lambda^2)`` on each
    kept direction and exactly nothing on the others. ``J_r J_r^T + lambda^2 I`` is regular
    (condition number at most ``1 + 1 / damping^2``), so along a motion that keeps the rank
    (the rigid-body structure keeps it) G is smooth and eq. 23's formula
    (:func:`~visadapt.laws.law.reference_acceleration`, ``dG = -G (dJ J^T + J dJ^T +
    2 lambda lambda' I) G``) is the reference's exact rate; lambda follows sigma_1, whose rate
    is ``u_1^T dJ v_1``.

    Returns:
        ``(J_r, G, sigma, lam, slope, u, v)``: sigma the smallest kept singular value (a
        diagnostic), lam [px m/rad], ``slope = d lambda / d sigma_1 = damping``, (u, v) the
        top singular pair; the rest as :func:`~visadapt.laws.law.gram_inverse`.
    """
    w, V = np.linalg.eigh(mm(J, J.T))
    rows, top = w.shape[0], w[-1]
    u = np.ascontiguousarray(V[:, -1])
    v = np.zeros(J.shape[1])
    if not top > 0.0:  # J = 0: no reference
        return J.copy(), np.zeros((rows, rows)), 0.0, 0.0, 0.0, u, v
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
    lam = damping * sigma_1
    G = mm(V / (w + lam * lam), V.T)
    gevm(v, u, Jr, 1.0 / sigma_1, 0.0)
    return Jr, G, math.sqrt(kept), lam, damping, u, v
