"""Physically consistent dynamic estimates: projection onto the set every real arm lies in.

In full coordinates (ten per body, ``[m, mx, my, mz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz]``,
Pinocchio's ``toDynamicParameters`` order, first moments and inertia about the body origin
in body axes) a body is physically realisable iff its **pseudo-inertia**

    J(pi) = [[Sigma, h], [h^T, m]],   Sigma = 1/2 tr(I) 1 - I,   h = (mx, my, mz)

(``Sigma = int r r^T dm``, the second moment of the mass distribution) is positive
semi-definite (Wensing, Kim & Slotine, "Linear matrix inequalities for physically consistent
inertial parameter identification", IEEE RA-L 2017). Two more bounds come from the URDF:

* the body's mass is at most ``m_max`` [kg] (the arm's total mass times a margin);
* the body's mass lies within ``L`` [m] of its joint origin (:func:`~visadapt.regressors.
  inertial.arm_size`), the ball case of the bounding-ellipsoid constraint of the same paper:
  ``int (L^2 - |r|^2) dm = L^2 m - 1/2 (Ixx + Iyy + Izz) >= 0``.

Each is convex, and the set C of parameters meeting all of them (every body) contains the
true arm's parameters as long as the arm is physically realisable and within those bounds.

**The projection** (:func:`project_consistent`) moves an estimate ``y`` to a point of C, the
projection of ``y``, in the metric ``|x|_W^2 = x^T Gamma^-1 x`` of the adaptation gain, onto
the intersection of *supporting half-spaces* of C, added as the point violates them until it
is in C: for the most negative eigenvalue of a body's ``J`` with
unit eigenvector ``v`` the half-space ``{x : v^T J(x) v >= 0}`` (linear in x, and containing
C), and the mass and size bounds, which are half-spaces themselves. The projection onto
half-spaces ``{G x >= c}`` in that metric is ``y + Gamma G^T lam``, ``lam >= 0`` minimising
``1/2 lam^T G Gamma G^T lam - lam^T (c - G y)`` (a small non-negative least-squares problem).

**What it does to Theorem 1.** Theorem 1's Lyapunov function carries the dynamic estimates
as ``1/2 Da_d^T Gamma_d^-1 Da_d`` (``Da_d = a_d_hat - a_d``). The projection onto a convex set
H containing the true ``a_d`` in the Gamma^-1 metric is non-expansive towards it:
``|P(y) - a_d|_W^2 <= |y - a_d|_W^2 - |P(y) - y|_W^2`` (the projection theorem). Each
half-space above contains C, hence ``a_d``, and so does their intersection; so the
projection can only lower V (by at least the squared W-length of the correction), wherever
the iteration stops. The rate law (eq. 29/36) is untouched: between projections V-dot <= 0 as
before. The projection acts only on an estimate outside C (an estimate inside is returned as
it is): it removes only a component that points out of a convex set containing the truth.
With the continuous-time law the same statement is Ioannou & Sun's projection (Robust
Adaptive Control, 1996, sec. 8.5.1); here it is applied to the sampled estimates after each
forward-Euler step, where the inequality above is exact.
"""

from __future__ import annotations

import numpy as np

from .._numerics.jit import kernel
from .small_solvers import nonnegative_qp, positive_definite, symmetric_eigen4

__all__ = ["ConsistentSet", "body_violation", "consistent_set", "project_bodies",
           "project_consistent", "projector", "pseudo_inertia"]

#: Half-spaces at most per projection. An estimate one Euler step outside C needs one per
#: violated body; the iteration stops as soon as every constraint holds to the tolerance.
MAX_CUTS = 400
#: The same for one body alone (a gain that couples no two bodies, :func:`project_bodies`).
MAX_CUTS_BODY = 200
#: The dual QP meets each half-space to this fraction of the set's tolerance (``tol`` x
#: ``m_max L^2``): well inside it, so a cut the QP calls met is met for the outer test too.
QP_FRACTION = 1e-3
#: Cuts tried first per body (an estimate one Euler step outside needs one or two).
FEW_CUTS = 6

#: Relative tolerance of "holds": ``lambda_min(J) >= -TOL * scale`` (scale: the body's
#: ``m_max L^2`` [kg m^2]); the same for the two bounds.
TOL = 1e-10


@kernel
def pseudo_inertia(pi: np.ndarray, out: np.ndarray) -> None:
    """The 4x4 pseudo-inertia of one body's 10 parameters ``pi`` [kg, kg m, kg m^2] into ``out``."""
    m, hx, hy, hz = pi[0], pi[1], pi[2], pi[3]
    ixx, ixy, iyy, ixz, iyz, izz = pi[4], pi[5], pi[6], pi[7], pi[8], pi[9]
    half = 0.5 * (ixx + iyy + izz)
    out[0, 0], out[1, 1], out[2, 2], out[3, 3] = half - ixx, half - iyy, half - izz, m
    out[0, 1] = out[1, 0] = -ixy
    out[0, 2] = out[2, 0] = -ixz
    out[1, 2] = out[2, 1] = -iyz
    out[0, 3] = out[3, 0] = hx
    out[1, 3] = out[3, 1] = hy
    out[2, 3] = out[3, 2] = hz


@kernel
def _eigen_row(v: np.ndarray, g: np.ndarray) -> None:
    """``g`` (10,) with ``g . pi = v^T J(pi) v`` for the unit 4-vector ``v`` (J linear in pi)."""
    wx, wy, wz, u = v[0], v[1], v[2], v[3]
    half = 0.5 * (wx * wx + wy * wy + wz * wz)
    g[0] = u * u
    g[1], g[2], g[3] = 2.0 * u * wx, 2.0 * u * wy, 2.0 * u * wz
    g[4], g[6], g[9] = half - wx * wx, half - wy * wy, half - wz * wz
    g[5], g[7], g[8] = -2.0 * wx * wy, -2.0 * wx * wz, -2.0 * wy * wz


@kernel
def body_violation(pi: np.ndarray, m_max: float, L2: float, J: np.ndarray) -> float:
    """How far one body's ``pi`` is outside its set, in kg m^2-like units: the largest of
    ``-lambda_min(J)``, ``(m - m_max) L2`` and ``-(L2 m - 1/2 tr I)`` (<= 0: inside)."""
    pseudo_inertia(pi, J)
    lam = np.linalg.eigvalsh(J)[0]
    worst = -lam
    worst = max(worst, (pi[0] - m_max) * L2)
    worst = max(worst, -(L2 * pi[0] - 0.5 * (pi[4] + pi[6] + pi[9])))
    return worst


@kernel
def _inside(x: np.ndarray, m_max: np.ndarray, L2: np.ndarray, tol: float) -> bool:
    """Whether every body of ``x`` meets its three constraints to ``tol`` x ``m_max L^2``."""
    J = np.empty((4, 4))
    for b in range(m_max.size):
        lo = 10 * b
        scale = m_max[b] * L2[b]
        if x[lo] > m_max[b] * (1.0 + tol):
            return False
        if L2[b] * x[lo] - 0.5 * (x[lo + 4] + x[lo + 6] + x[lo + 9]) < -tol * scale:
            return False
        pseudo_inertia(x[lo:lo + 10], J)
        if not positive_definite(J, tol * scale):
            return False
    return True


@kernel
def _violated_rows(x: np.ndarray, m_max: np.ndarray, L2: np.ndarray, tol: float,
                   G: np.ndarray, c: np.ndarray, k: int) -> int:
    """Append to ``G x >= c`` (rows from ``k`` on) every constraint ``x`` violates by more
    than ``tol`` x its body's scale ``m_max L^2``: per body the eigenvector row of each
    negative eigenvalue of J, the mass bound, the size bound. Returns the new row count
    (``k``: every constraint holds; no more rows than ``G`` has)."""
    J = np.empty((4, 4))
    V = np.empty((4, 4))
    lam = np.empty(4)
    row = np.empty(10)
    for b in range(m_max.size):
        lo = 10 * b
        scale = m_max[b] * L2[b]
        pseudo_inertia(x[lo:lo + 10], J)
        symmetric_eigen4(J, lam, V)
        for n in range(4):  # v^T J(x) v >= 0 at each eigenvector of a negative eigenvalue
            if lam[n] < -tol * scale and k < c.size:
                _eigen_row(V[:, n].copy(), row)
                G[k, lo:lo + 10] = row
                c[k] = 0.0
                k += 1
        if x[lo] > m_max[b] * (1.0 + tol) and k < c.size:  # -L^2 m >= -L^2 m_max
            G[k, lo] = -L2[b]  # (every row in kg m^2, so one tolerance fits them all)
            c[k] = -m_max[b] * L2[b]
            k += 1
        size = L2[b] * x[lo] - 0.5 * (x[lo + 4] + x[lo + 6] + x[lo + 9])
        if size < -tol * scale and k < c.size:  # L^2 m - 1/2 tr I >= 0
            G[k, lo], G[k, lo + 4], G[k, lo + 6], G[k, lo + 9] = L2[b], -0.5, -0.5, -0.5
            c[k] = 0.0
            k += 1
    return k


@kernel
def project_consistent(x: np.ndarray, gamma: np.ndarray, m_max: np.ndarray, L2: np.ndarray,
                       max_cuts: int, tol: float) -> int:
    """Project the full-coordinate estimate ``x`` (10 n_b,) onto the consistent set in the
    ``gamma^-1`` metric, in place (module docstring); ``m_max`` [kg], ``L2`` [m^2] per body.

    Outer approximation: the supporting half-spaces ``x`` violates are added to a list and
    ``x`` becomes the exact projection of the input onto the intersection of the listed
    half-spaces (a polyhedron containing the set: each step keeps the non-expansive
    inequality of the module docstring), until every constraint holds to ``tol`` x the
    body's ``m_max L^2`` (the dual QP meets each half-space to ``QP_FRACTION`` of that), or
    until ``max_cuts`` or a round whose new cuts move nothing: stopping there keeps the
    inequality too. Returns the number of half-spaces used (0: ``x`` was inside)."""
    if _inside(x, m_max, L2, tol):  # (the common case: no allocation)
        return 0
    p = x.size
    y = x.copy()
    prev = x.copy()
    wtol = QP_FRACTION * tol * np.min(m_max * L2)  # (every row is in kg m^2)
    G = np.zeros((max_cuts, p))  # the half-spaces G[i] . x >= c[i]
    c = np.zeros(max_cuts)
    GG = np.zeros((max_cuts, p))  # Gamma G[i]
    H = np.zeros((max_cuts, max_cuts))
    r = np.zeros(max_cuts)
    lam = np.zeros(max_cuts)
    k = 0
    while k < max_cuts:
        if k > 0 and _inside(x, m_max, L2, tol):  # (the cheap test first)
            break
        k_new = _violated_rows(x, m_max, L2, tol, G, c, k)
        if k_new == k:
            break
        for i in range(k, k_new):
            GG[i] = gamma @ G[i]
            r[i] = c[i] - G[i] @ y
        for i in range(k_new):
            for j in range(max(i, k), k_new):
                H[i, j] = H[j, i] = G[i] @ GG[j]
        k = k_new
        if k == 1:  # one half-space: its projection in closed form
            lam[0] = max(r[0], 0.0) / H[0, 0] if H[0, 0] > 0.0 else 0.0
        else:
            nonnegative_qp(H, r, k, lam, wtol)
        x[:] = y
        for i in range(k):
            x += lam[i] * GG[i]
        if np.array_equal(x, prev):  # the new cuts moved nothing: no progress is possible
            break
        prev[:] = x
    return k


@kernel
def project_bodies(x: np.ndarray, blocks: np.ndarray, m_max: np.ndarray, L2: np.ndarray,
                   max_cuts: int, tol: float) -> int:
    """:func:`project_consistent` for a gain without coupling between bodies (``blocks``
    (n_b, 10, 10): the diagonal blocks of Gamma; a diagonal Gamma_d is one): then the
    projection separates into one 10-parameter projection per body (the same point, at a
    fraction of the cost). Returns the half-spaces used over all bodies."""
    used = 0
    for b in range(m_max.size):
        xb, mb, lb = x[10 * b:10 * b + 10], m_max[b:b + 1], L2[b:b + 1]
        if _inside(xb, mb, lb, tol):
            continue
        y = xb.copy()  # a few cuts first (small arrays); all of them if that is not enough
        n = project_consistent(xb, blocks[b], mb, lb, min(FEW_CUTS, max_cuts), tol)
        if n >= FEW_CUTS and not _inside(xb, mb, lb, tol):
            xb[:] = y
            n = project_consistent(xb, blocks[b], mb, lb, max_cuts, tol)
        used += n
    return used


class ConsistentSet:
    """The physically consistent set of a full-coordinate dynamic regressor's estimates.

    Args:
        dynamics: a :class:`~visadapt.regressors.dynamic.DynamicRegressor` in ``"full"``
            coordinates without ``split_gravity``.
        mass_margin: every body's mass at most this times the model's total mass (and the
            mass within the arm's size L of each joint origin, :func:`~visadapt.regressors.
            inertial.arm_size`); the default 1 is the URDF's own arm mass.
        backend: "auto", "numba" or "numpy": who runs :func:`project_consistent`
            (:func:`visadapt._numerics.jit.backend`).

    Raises:
        InvalidParameterization: other coordinates (base or user coordinates mix bodies: no
            per-body pseudo-inertia), or ``mass_margin`` not > 0.
    """

    def __init__(self, dynamics, mass_margin: float = 1.0, backend: str = "auto"):
        from .._numerics.jit import backend as kernels
        from ..errors import InvalidParameterization
        from ..regressors.inertial import arm_size

        if getattr(dynamics, "coordinates", None) != "full" or dynamics.split_gravity:
            raise InvalidParameterization(
                "the physically consistent set needs full coordinates (10 per body, no "
                f"split_gravity), got {getattr(dynamics, 'coordinates', type(dynamics).__name__)!r}")
        if not (np.isfinite(mass_margin) and mass_margin > 0):
            raise InvalidParameterization(f"mass_margin must be > 0, got {mass_margin!r}")
        M, L = arm_size(dynamics.model)
        nb = dynamics.p // 10
        self.m_max = np.full(nb, float(mass_margin) * M)
        self.L2 = np.full(nb, L * L)
        k = kernels(__name__, backend)
        self._project, self._project_bodies = k.project_consistent, k.project_bodies

    def violation(self, a) -> np.ndarray:
        """Each body's :func:`body_violation` of the estimate ``a`` (10 n_b,) [kg m^2]."""
        a = np.asarray(a, dtype=float)
        J = np.empty((4, 4))
        return np.array([body_violation(a[10 * b:10 * b + 10], self.m_max[b], self.L2[b], J)
                         for b in range(self.m_max.size)])

    def contains(self, a, tol: float = TOL) -> bool:
        """Whether every body of ``a`` meets its constraints to ``tol`` x ``m_max L^2``."""
        return bool(np.all(self.violation(a) <= tol * self.m_max * self.L2))

    def project_in_place(self, a: np.ndarray, gamma: np.ndarray) -> int:
        """Project the float64 array ``a`` (10 n_b,) in place (``gamma``: a C-contiguous
        float64 (p, p) gain, or its (n_b, 10, 10) diagonal blocks when it couples no two
        bodies, :meth:`gain_blocks`); returns the number of half-spaces used (0: inside)."""
        if gamma.ndim == 3:
            return self._project_bodies(a, gamma, self.m_max, self.L2, MAX_CUTS_BODY, TOL)
        return self._project(a, gamma, self.m_max, self.L2, MAX_CUTS, TOL)

    def gain_blocks(self, gamma) -> np.ndarray:
        """``gamma`` (p, p) as its (n_b, 10, 10) diagonal blocks when it couples no two
        bodies (then :meth:`project_in_place` projects body by body), else ``gamma``
        itself (C-contiguous float64)."""
        g = np.ascontiguousarray(gamma, dtype=float)
        nb = self.m_max.size
        blocks = np.array([g[10 * b:10 * b + 10, 10 * b:10 * b + 10] for b in range(nb)])
        mask = np.kron(np.eye(nb), np.ones((10, 10))) > 0
        return blocks if not np.any(g[~mask]) else g

    def project(self, a, gamma) -> np.ndarray:
        """``a`` projected onto the set in the ``gamma^-1`` metric (a new array; ``gamma``
        the (p, p) symmetric positive definite adaptation gain)."""
        x = np.array(a, dtype=float)
        self.project_in_place(x, self.gain_blocks(gamma))
        return x


def consistent_set(dynamics, backend: str = "auto") -> ConsistentSet | None:
    """The :class:`ConsistentSet` of ``dynamics`` when it is in full coordinates without
    ``split_gravity`` (the coordinates robust mode's torque laws adapt in), else None (base
    and user coordinates mix bodies: no per-body pseudo-inertia to keep PSD)."""
    if dynamics is None or getattr(dynamics, "coordinates", None) != "full" or dynamics.split_gravity:
        return None
    return ConsistentSet(dynamics, backend=backend)


def projector(robust, dynamics, gamma, part: slice, backend: str = "auto"):
    """Robust mode's projection of the dynamic estimates for a controller: a callable that
    projects ``estimates[part]`` (float64, in place) onto :func:`consistent_set` of
    ``dynamics`` in the ``gamma^-1`` metric (``gamma``: Gamma_d, (p, p)); its ``.set`` is the
    :class:`ConsistentSet`. None in paper mode (``robust`` None) or without such a set."""
    cs = consistent_set(dynamics, backend) if robust is not None else None
    if cs is None:
        return None
    blocks = cs.gain_blocks(gamma)

    def project(estimates: np.ndarray) -> None:
        cs.project_in_place(estimates[part], blocks)

    project.set = cs
    return project
