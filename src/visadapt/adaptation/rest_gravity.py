"""The dynamic adaptation at rest: the gravity regressor only.

While the reference rests (``dx_d = ddx_d = 0``, :func:`~.modifications.at_rest`, the test the
kinematic rest dead zone uses) robust mode's torque laws keep their torque, eq. 28 / 35 with
the full ``Y_d(q, dq, dq_r, ddq_r) a_d_hat``, and adapt with the gravity columns only:

    da_d/dt = -Gamma_d Y_g(q)^T s,      Y_g(q) = Y_d(q, 0, 0, 0),  Y_g a_d = g(q),

in place of eqs. 29 / 36's ``-Gamma_d Y_d^T s``. ``Y_d - Y_g`` is the regressor of
``M(q) ddq_r + C(q, dq) dq_r``: linear in ddq_r, bilinear in (dq, dq_r). At rest those are
driven by the image error alone, so by the camera's noise, and so is ``s = dq - dq_r``: their
product integrates a random walk plus a mean of the noise's variance (errors in variables, as
the kinematic gradient's ``E[Y_z^T Delta x]``), in directions the held pose does not observe.
``Y_g(q)`` depends on the measured joints only, so ``Y_g^T s`` carries no such product; near a
held pose q* the update stays in the range of ``Gamma_d Y_g(q*)^T`` (n directions), where it
is the integral loop that holds the gravity error: ``d(Y_g a_d_hat)/dt = -Y_g Gamma_d Y_g^T s``
(positive semi-definite, definite on the joints gravity loads; its gain bounded at the held
pose by the rest gain below: ``docs/robust.md``, "Dynamic estimates at a held set-point",
"Long set-points under noise").

**What it does to Theorem 1.** With ``M ds/dt + C s = f + Y_d Da`` (f the feedback of eq. 28
or 35, ``Da = a_d_hat - a_d``) and ``V1 = 1/2 s^T M s + 1/2 Da^T Gamma_d^-1 Da``, eqs. 29 / 36
give ``dV1/dt = s^T f <= -c s^T K s`` (c = 1 for eq. 28; c > 0 for eq. 35 with its
null-space damping, :func:`visadapt.laws.torque.null_space_damping`). The rest update leaves
the cross term ``s^T (Y_d - Y_g) Da`` uncancelled:

    dV1/dt <= -c lambda_min(K) |s|^2 + |s| |Y_d - Y_g| |Da|,
    |Y_d - Y_g| <= c_M |ddq_r| + c_C |dq| |dq_r|,

with |Da| bounded by the dynamic estimates' box (the projection keeps a_d_hat in it, the truth
lies in it: :mod:`.inertial_set`; without a box, the switching leakage's physical bounds,
:mod:`.leakage`) and c_M, c_C bounds of M and of the Christoffel form over the joint range.
So ``dV1/dt < 0`` whenever ``|s| > |Y_d - Y_g| |Da| / (c lambda_min(K))``: the classic
dead-zone argument, ``s`` ultimately in a residual set whose size is that of the reference's
rates at rest, which the noise alone drives (first order in it through ddq_r, second order
through dq dq_r); the kinematic loop has s as its input (``dq = dq_r + s``), so Delta x ends in
a residual set of the corresponding size. While the reference moves the measure is off and
Theorem 1 is exact; where the rest gain below leaves Gamma_d as it is, V1 is the same
function in both regimes (only its rate changes) and switching adds no jump (else: the rest
gain's proof). Paper mode never uses it.

**The rest gain: the gravity loop no faster than the image loop.** At rest
``Y_g^T s = Y_g^T dq + alpha Y_g^T J*^+ z_hat Delta x`` (``dq_r = -alpha J*^+ z_hat Delta x``
plus null-space terms): the update is an integral action on the image error, behind the
image loop of rate alpha [1/s]. Gamma_d is sized for a moving reference at the task's typical
speed (:func:`visadapt.laws.tuning.dynamic_adaptation_gain`), and a held set-point's typical
speed is small: on the Panda its Gamma_d is about 1750 x a circle's (median 7.4e3 against
4.2), and the gravity loop at the held pose then chatters at 100 Hz between the bounds of the
box, noise or not. :meth:`RestGravity.limit` bounds the rest update's gain coordinate by
coordinate, with the sizing rule's own form and the image gain as its rate,

    G_ii = g_i Gamma_ii,   g_i = min(1, alpha / (Gamma_ii p_row max_j Y_g,ji(q)^2 / K_jj)),

p_row the most gravity columns acting on one joint: then every diagonal entry of the gravity
loop's stiffness ``S = Y_g G Y_g^T`` is at most ``alpha K_jj``, its overdamped rates
(``K^-1 S``, s quasi-static) at the image loop's scale, not above it. No number is added (alpha,
K, Gamma_d and the regressor at the measured q). A coordinate Gamma_d already holds to that
rate keeps its gain (g_i = 1), and a diagonal Gamma_d only (robust mode's with the box or the
leakage is diagonal; another Gamma_d keeps the rest update unchanged).

*Its proof.* At rest, ``V1 = 1/2 s^T M s + 1/2 Da^T G^-1 Da`` with the positive definite
diagonal ``G(q) <= Gamma_d``: the rate above holds with the same residual set, plus
``1/2 Da^T d(G^-1)/dt Da``, zero while q holds and otherwise of the size of the joint speed,
which at rest the noise drives (the same residual set's kind). The box is a clip, the
projection in every diagonal metric, so it lowers this V1 as it lowers Theorem 1's. Entering
rest, V1 changes metric (Gamma_d^-1 to G^-1 >= Gamma_d^-1): a jump up by at most the factor
``1 / min g_i``, once per held set-point (and back down when the reference moves again); with
finitely many switches the estimates stay bounded, and in the box in any case. Full
coordinates' consistency projection (:mod:`.consistency`) is in the Gamma_d^-1 metric, not in
G^-1: there the bound on V1 at rest rests on the box alone.
"""

from __future__ import annotations

import numpy as np

from .._numerics.absent import absent, is_absent
from .._numerics.jit import backend as kernels
from .modifications import at_rest

__all__ = ["RestGravity"]


class RestGravity:
    """Which dynamic regressor the adaptation uses at a step: the gravity call
    ``Y(q, 0, 0)`` while the reference rests and the measure is on, else :func:`absent`
    (the published ``Y_d``); :func:`visadapt.laws.torque.dynamic_stage` takes either.

    Args:
        dynamics: the :class:`~visadapt.regressors.dynamic.DynamicRegressor` (None: a
            kinematic law).
        on: the measure is on (robust mode's ``Robustness.rest_gravity``).
        gains: the controller's :class:`~visadapt.laws.gains.GainMatrices` (alpha, K,
            Gamma_d: the rest gain of :meth:`limit`; None: no limit).
        backend: the kernels' backend ("auto", "numba", "numpy").
    """

    def __init__(self, dynamics, on: bool, gains=None, backend: str = "auto"):
        self.dynamics, self.on = dynamics, bool(on and dynamics is not None)
        self.moving = absent(2)  # the regressor while the reference moves: the published Y_d
        self._rate = None  # (alpha [1/s], diag K [N m s/rad], diag Gamma_d): limit's constants
        if self.on and gains is not None and gains.Gamma_d.size:
            G = np.asarray(gains.Gamma_d, dtype=float)
            if np.count_nonzero(G - np.diag(np.diag(G))) == 0:
                self._rate = (np.diag(gains.K).copy(), np.diag(G).copy(), float(gains.alpha))
                self._assemble = kernels("visadapt.regressors.slotine_li", backend).assemble
                self._rest_gain = kernels("visadapt.adaptation.modifications", backend).rest_gain

    def call(self, q: np.ndarray, calls: tuple, dx_d: np.ndarray, ddx_d: np.ndarray,
             elapsed: float) -> np.ndarray:
        """``Y(q, 0, 0)`` (n, 10 n_bodies) if on, after the start (``elapsed`` = t - t0 > 0
        [s]) and while the desired image rests (``dx_d`` [px/s], ``ddx_d`` [px/s^2] exactly
        0), else absent. ``calls``: this step's
        :meth:`~visadapt.regressors.dynamic.DynamicRegressor.raw` (the split form's third is
        the gravity call: no call more).

        The start instant is excluded: robust mode blends every reference in from the start
        image with zero rates at t0, a circle's as a set-point's, so its rates there cannot
        tell a resting reference from a moving one (one instant: nothing for the proof, and
        a moving reference's run is the published law's, bit for bit)."""
        if self.on and elapsed > 0.0 and at_rest(dx_d, ddx_d):
            return self.dynamics.gravity_call(q, calls)
        return self.moving

    @property
    def limited(self) -> bool:
        """Whether :meth:`limit` bounds the rest gain (the measure on, a diagonal Gamma_d)."""
        return self._rate is not None

    def rest_gain(self, Yg: np.ndarray) -> np.ndarray:
        """``g`` (p,) in (0, 1] of the rest gain ``G = diag(g) Gamma_d`` (module docstring)
        at the gravity call ``Yg`` (n, 10 n_bodies) of the measured q."""
        g = np.empty(self._rate[1].size)
        self._rest_gain(self._assemble(Yg, Yg, Yg, *self.dynamics.assembly)[0], *self._rate, g)  # Y_g(q) (n, p)
        return g

    def limit(self, rates: np.ndarray, Yg: np.ndarray) -> None:
        """At rest (``Yg`` the gravity call, not absent) the dynamic rates ``rates[:p]``
        (``-Gamma_d Y_g^T s``, in place) become ``-G Y_g^T s`` with the rest gain of
        :meth:`rest_gain`; nothing while the reference moves or without a diagonal
        Gamma_d. (Inside the box the switching leakage is zero, so nothing else is scaled.)"""
        if self._rate is not None and not is_absent(Yg):
            g = self.rest_gain(Yg)
            rates[:g.size] *= g
