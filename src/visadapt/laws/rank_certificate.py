"""The start certificate: J*^ keeps full row rank over the declared uncertainty.

Theorem 1's step 3 needs J*^ of full row rank along the run. :func:`certify` checks, before
the law starts, at each pose (q, x_mid) of the task,

    sigma_min(J*^(q, x_mid, a)) >= bound,

the poses being the start (its configuration and ``(x + x_d) / 2``) and the task's poses the
box carries (:meth:`~visadapt.adaptation.parameter_sets.KinematicBox.with_poses`: the
scenarios give the configurations where the nominal model images the target at instants
over one period, so the task's image region is covered at those samples). The bound is
robust mode's relative rank-loss threshold, ``damping_rel`` x sigma_min(J*^) at the start
with the initial estimates (:meth:`~visadapt.laws.robust.Robustness.rank_loss_threshold`),
below which the damped inverse treats J*^ as losing rank and leaves Theorem 1.
Two sets of parameters a, two levels:

1. **Every camera and arm within the declared tolerances** (the box's ``physical`` samples:
   :func:`~visadapt.adaptation.parameter_sets.physical_samples`, the tolerances' extremes,
   the nominal system first). This is what refuses a start (:class:`~visadapt.errors.
   UncertifiedStart`): if one admissible true system has J* near rank loss at a task pose,
   the task is not well posed for the declared uncertainty, whatever the law does.
2. **Every estimate the projection allows** (the box itself, 2^(m1+m2) vertices; reported,
   not refused): the box is an outer bound of the products in (1), in many more dimensions
   (Panda, generic unknowns: 55 box coordinates for 20 physical ones), and measured it holds
   rank-deficient points for the xArm7 and the 3-point Panda at the default tolerances. Where
   it is certified, the damping never acts for rank loss at those poses while the estimates
   stay in the box (they do: the projection); where not, the damping and the rank guard stay
   the guard for the part of the box the search found below the bound.

**How (a search, stated as such).** J*^ is affine in (a_z, a_z_perp) at a fixed pose,
``J(a) = J(c) + sum_i (a_i - c_i) B_i``, so each pose is decomposed once and every candidate
costs one small product. Level 1 evaluates every sample. Level 2: :data:`VERTICES` seeded
random vertices of the box and :data:`INTERIOR` seeded interior points (sigma_min is not
concave: its minimum over a box need not be at a vertex), then projected gradient descent on
sigma_min (``d sigma / d a_i = u^T B_i v``, clipped to the box) from the :data:`DESCENTS`
worst ones. Neither is a proof that no point is lower (that would need a global bound; the
Weyl bound ``sigma(c) - sum r_i |B_i|`` is negative for every arm here).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import UncertifiedStart

__all__ = ["Certificate", "affine_jacobian", "certify", "smallest_sigma"]

#: seeded random vertices of the box tried at each pose
VERTICES = 192
#: seeded uniform interior points tried at each pose
INTERIOR = 64
#: worst candidates refined by projected gradient descent, and its iterations
DESCENTS, DESCENT_STEPS = 3, 25


def affine_jacobian(controller, q, mid, centre):
    """``(J_c, B)``: J*^ at the estimates ``centre`` (m1 + m2,) and its derivatives
    ``B[i] = dJ*^/da_i`` (m1 + m2, 2N, n), at configuration q and image midpoint ``mid``."""
    c = np.asarray(centre, dtype=float)
    p = controller.p
    full = np.zeros(p + c.size)
    full[p:] = c
    J_c = controller.image_jacobian(q, mid, mid, full)
    B = np.empty((c.size, *J_c.shape))
    for i in range(c.size):
        full[p + i] = c[i] + 1.0
        B[i] = controller.image_jacobian(q, mid, mid, full) - J_c  # exact: J*^ is affine in a
        full[p + i] = c[i]
    return J_c, B


def _sigma(J_c, B, d):
    """``(sigma_min, gradient)`` of ``J_c + sum d_i B_i``."""
    U, S, Vt = np.linalg.svd(J_c + np.tensordot(d, B, axes=1), full_matrices=False)
    u, v = U[:, -1], Vt[-1]
    return float(S[-1]), np.einsum("r,irc,c->i", u, B, v)


def smallest_sigma(J_c, B, lower, upper, centre, rng) -> float:
    """The smallest sigma_min(J*^) the search of the module docstring finds over the box
    ``[lower, upper]`` (offsets from ``centre`` are the affine coordinates of ``B``)."""
    lo, hi = np.asarray(lower, float) - centre, np.asarray(upper, float) - centre
    m = lo.size
    cands = np.vstack([np.zeros((1, m)), np.where(rng.random((VERTICES, m)) < 0.5, lo, hi),
                       lo + rng.random((INTERIOR, m)) * (hi - lo)])
    values = np.linalg.svd(J_c + np.tensordot(cands, B, axes=1), compute_uv=False)[:, -1]
    best = float(values.min())
    width = np.maximum(hi - lo, 1e-300)
    for k in np.argsort(values)[:DESCENTS]:
        d, step = cands[k].copy(), 0.05
        s, g = _sigma(J_c, B, d)
        for _ in range(DESCENT_STEPS):  # a step of `step` x the box's width, scaled
            scale = np.abs(g * width).max()
            if not scale > 0.0:
                break
            trial = np.clip(d - step * g * width * width / scale, lo, hi)
            s_t, g_t = _sigma(J_c, B, trial)
            if s_t < s:
                d, s, g, step = trial, s_t, g_t, min(2.0 * step, 0.5)
            else:
                step *= 0.5
        best = min(best, s)
    return float(best)


class Certificate(NamedTuple):
    """What :func:`certify` found [px m/rad]: the smallest sigma_min(J*^) over the admissible
    systems (``physical``, level 1) and over the box (``box``, level 2), against ``bound``."""

    physical: float
    box: float
    bound: float

    @property
    def box_certified(self) -> bool:
        """Whether level 2 holds too (the damping never acts for rank loss in the box)."""
        return self.box >= self.bound


def certify(controller, box, start, rel: float, estimates=None, seed: int = 0) -> Certificate:
    """Check the certificate (module docstring) at the start pose ``start = (q, x, x_d)`` and
    the box's task poses, with the bound ``rel`` x sigma_min(J*^) at the start for the
    ``estimates`` (default: the controller's own current ones).

    Raises:
        UncertifiedStart: level 1 falls below the bound [px m/rad] at a pose (naming it)."""
    rng = np.random.default_rng(seed)
    q, x, x_d = start
    J0 = controller.image_jacobian(q, x, x_d, estimates)
    bound = float(rel) * float(np.linalg.svd(J0, compute_uv=False)[-1])
    poses = [("the start", q, 0.5 * (np.asarray(x, float) + np.asarray(x_d, float)))]
    poses += [(f"task pose {k + 1} of {len(box.poses)}", qk, mk) for k, (qk, mk) in enumerate(box.poses)]
    centre = 0.5 * (box.lower + box.upper)
    physical, in_box = np.inf, np.inf
    for where, qk, mid in poses:
        J_c, B = affine_jacobian(controller, qk, mid, centre)
        if box.physical is not None:
            J = J_c + np.tensordot(box.physical - centre, B, axes=1)
            s = float(np.linalg.svd(J, compute_uv=False)[:, -1].min())
            if s < bound:
                raise UncertifiedStart(s, bound, where)
            physical = min(physical, s)
        in_box = min(in_box, smallest_sigma(J_c, B, box.lower, box.upper, centre, rng))
    return Certificate(float(physical), float(in_box), float(bound))
