"""Bounded camera and kinematic estimates: the box the declared tolerances imply, and the
projection onto it.

**The set.** The user states how well the camera and the arm are known
(:class:`Tolerances`: focal lengths, principal point, camera position and orientation, link
translations, each within a tolerance of its nominal value). The law does not adapt those
physical quantities but products of them: a_z and a_z_perp are base combinations of the
monomials ``p_j t_m`` of the camera matrix entries p and the translation entries t
(:mod:`visadapt.regressors.image`; for the paper's arm ``a_z_perp = [f beta l2, f beta l3]``).
Their bounds are derived by **interval arithmetic**, never by sampling:

1. every entry of ``H = K [R | -R c]`` (:func:`camera_matrix_box`): ``R = dR R_0`` with a
   rotation dR of angle at most ``angle_deg``, so ``|R - R_0|_ij <= |dR - 1|_2 =
   2 sin(angle / 2)``; ``c = c_0 + delta``, ``|delta| <= position``, so
   ``|R c - R_0 c_0|_i <= 2 sin(angle / 2) |c_0| + position``; K's entries in their
   intervals; each entry of H the interval sum of interval products;
2. every translation entry within ``translation x |its nominal value|``
   (:func:`translation_box`);
3. the unknowns p, t of the regressor's parameterisations from those (their least-squares
   coordinates: midpoint mapped, radius through the absolute values of the map), then the
   monomials and their base combinations (:meth:`~visadapt.regressors.image.ImageRegressor.
   base_value_box`).

Each step is an outer bound, so the box contains the true (a_z, a_z_perp) whenever the true
camera and arm are within the tolerances of the nominal ones (and the parameterisation can
hold them). It is wider than the set of products the tolerances allow (the products share
factors; measured 1.1-1.4 x the hull of 2000 seeded samples on the Panda), never narrower.

**The projection** (:func:`clip_box`), after each forward-Euler step of the estimates: with a
diagonal Gamma (robust mode's scaled gains are) the projection onto a box in the metric
``|x|^2 = x^T Gamma^-1 x`` separates by coordinate, and is the clip to ``[lo, hi]``.

**What it does to Theorem 1.** V2 carries ``1/2 Da^T Gamma^-1 Da`` for a_z and a_z_perp. The
projection onto a convex set containing the true a in that metric is non-expansive towards
it, ``|P(y) - a|_W^2 <= |y - a|_W^2 - |P(y) - y|_W^2`` (the projection theorem; Ioannou &
Sun, *Robust Adaptive Control*, sec. 8.5.1, for the continuous-time form): each projection
lowers V2 by at least the squared length of the correction, and between projections the rates
(30)-(31) are untouched, so V2-dot <= 0 as published. An estimate inside the box is left as
it is. Continuous timing (``--continuous``) integrates the estimates inside the ODE and does
not project (the switching leakage of :mod:`.leakage` bounds them there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._numerics.jit import kernel
from ..errors import InvalidParameterization, InvalidTolerance

__all__ = ["KinematicBox", "Tolerances", "camera_matrix_box", "clip_box", "kinematic_box",
           "physical_samples", "translation_box"]


@dataclass(frozen=True)
class Tolerances:
    """How far the true camera and arm may be from the nominal ones (each >= 0).

    The default covers the wrong estimates ``visadapt run`` starts from by default
    (``EstimateErrors()``: 20 % intrinsics, 5 cm, 5 deg, 10 % translations; the truth is then
    within 25 %, 12.5 % of the focal length, 5 cm, 5 deg and 11.1 % of the estimate):
    :meth:`covering` of those errors, the translation rounded up to 12 %.

    Attributes:
        focal: fx and fy each within ``(1 +- focal)`` x nominal (fraction; the focal length
            stays positive: at 1 or more its interval starts at 0).
        principal_point: u0, v0 each within ``principal_point`` x the nominal focal length
            (fraction).
        position: camera centre within this distance of the nominal one [m].
        angle_deg: camera orientation within this rotation angle of the nominal one [deg],
            below 180.
        translation: every link translation entry (and the feature offsets) within this
            fraction of its nominal value (fraction).
    """

    focal: float = 0.25
    principal_point: float = 0.125
    position: float = 0.05
    angle_deg: float = 5.0
    translation: float = 0.12

    def __post_init__(self):
        """Validate every field (:class:`~visadapt.errors.InvalidTolerance` names the bad one)."""
        for name, top in (("focal", math.inf), ("principal_point", math.inf), ("position", math.inf),
                          ("angle_deg", 180.0), ("translation", math.inf)):
            value = getattr(self, name)
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise InvalidTolerance(name, f"must be a number, got {value!r}") from None
            if not (math.isfinite(number) and 0.0 <= number < top):
                raise InvalidTolerance(name, f"must be finite, >= 0 and < {top:g}, got {value!r}")
            object.__setattr__(self, name, number)

    @classmethod
    def covering(cls, intrinsics: float, position: float, angle_deg: float,
                 translation: float) -> Tolerances:
        """The tolerances that contain the truth when the nominal values are the truth with
        the errors of :meth:`~visadapt.camera.pinhole.PinholeCamera.perturbed` and
        ``perturbed_translations`` (focal lengths and translations scaled by ``1 +- e``,
        principal point moved by up to ``e/2`` x the true focal length): ``e / (1 - e)``,
        ``e / (2 (1 - e))``, the position and the angle themselves."""
        for name, e in (("intrinsics", intrinsics), ("translation", translation)):
            if not (math.isfinite(e) and 0.0 <= e < 1.0):
                raise InvalidTolerance(name, f"an estimate error must be in [0, 1), got {e!r}")
        return cls(focal=intrinsics / (1.0 - intrinsics),
                   principal_point=0.5 * intrinsics / (1.0 - intrinsics), position=float(position),
                   angle_deg=float(angle_deg), translation=translation / (1.0 - translation))


def _interval_product(a, b):
    """``(lo, hi)`` of the products of the intervals ``a = (lo, hi)`` and ``b`` (elementwise)."""
    ends = np.array([a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]])
    return ends.min(0), ends.max(0)


def camera_matrix_box(camera, tol: Tolerances):
    """``(H_lo, H_hi)`` (3, 4): every entry of ``H = K [R | -R c]`` for every camera within
    ``tol`` of ``camera`` (a :class:`~visadapt.camera.pinhole.PinholeCamera`; the module
    docstring's step 1; the skew is taken as known)."""
    K = camera.K
    K_lo, K_hi = K.copy(), K.copy()
    for i, j, half in ((0, 0, tol.focal * K[0, 0]), (1, 1, tol.focal * K[1, 1]),
                       (0, 2, tol.principal_point * abs(K[0, 0])),
                       (1, 2, tol.principal_point * abs(K[1, 1]))):
        K_lo[i, j], K_hi[i, j] = K[i, j] - abs(half), K[i, j] + abs(half)
        if i == j and K[i, j] > 0:  # a focal length keeps its sign
            K_lo[i, j] = max(K_lo[i, j], 0.0)
        elif i == j:
            K_hi[i, j] = min(K_hi[i, j], 0.0)
    rho = 2.0 * math.sin(0.5 * math.radians(tol.angle_deg))
    R0, c0 = camera.rotation, camera.position
    M = np.hstack([R0, -(R0 @ c0)[:, None]])
    radius = np.hstack([np.full((3, 3), rho),
                        np.full((3, 1), rho * float(np.linalg.norm(c0)) + tol.position)])
    M_lo, M_hi = M - radius, M + radius
    M_lo[:, :3], M_hi[:, :3] = np.maximum(M_lo[:, :3], -1.0), np.minimum(M_hi[:, :3], 1.0)
    H_lo, H_hi = np.zeros((3, 4)), np.zeros((3, 4))
    for k in range(3):  # H_ij = sum_k K_ik M_kj, one interval product per k
        lo, hi = _interval_product((K_lo[:, k:k + 1], K_hi[:, k:k + 1]), (M_lo[k], M_hi[k]))
        H_lo, H_hi = H_lo + lo, H_hi + hi
    return H_lo, H_hi


def translation_box(theta, tol: Tolerances):
    """``(lo, hi)`` of every translation entry (n_blocks, 3) [m] within ``tol.translation``
    x its nominal value ``theta``."""
    theta = np.asarray(theta, dtype=float)
    half = tol.translation * np.abs(theta)
    return theta - half, theta + half


def _unknowns_box(par, box, what: str):
    """The interval of the unknowns of an affine parameterisation ``par`` (its least-squares
    coordinates) for a quantity in ``box = (lo, hi)``: midpoint through the map, radius
    through its absolute values (an outer bound)."""
    lo, hi = (np.asarray(v, dtype=float) for v in box)
    if par.size == 0:
        return np.zeros(0), np.zeros(0)
    B = par.basis.reshape(par.size, -1).T
    pinv = np.linalg.pinv(B)
    mid = par.coordinates(0.5 * (lo + hi), what)
    radius = np.abs(pinv) @ (0.5 * (hi - lo)).ravel()
    return mid - radius, mid + radius


@dataclass(frozen=True, eq=False)
class KinematicBox:
    """Bounds on the kinematic estimates: ``lo_z <= a_z <= hi_z``, ``lo_perp <= a_z_perp <=
    hi_perp`` (the coordinates of an :class:`~visadapt.regressors.image.ImageRegressor`).

    Attributes:
        lo_z, hi_z: (m1,); lo_perp, hi_perp: (m2,).
        poses: the task's poses the start certificate checks besides the start itself
            (:mod:`visadapt.laws.rank_certificate`): ``((q, x_mid), ...)``, a configuration
            (nq,) and the image midpoint ``(x + x_d) / 2`` (2N,) [px] there.
        physical: (S, m1 + m2) the parameters of S seeded cameras and arms within the
            tolerances (:func:`physical_samples`; the certificate's systems), or None.
    """

    lo_z: np.ndarray
    hi_z: np.ndarray
    lo_perp: np.ndarray
    hi_perp: np.ndarray
    poses: tuple = ()
    physical: np.ndarray | None = None

    def __post_init__(self):
        for lo, hi, what in ((self.lo_z, self.hi_z, "a_z"), (self.lo_perp, self.hi_perp, "a_z_perp")):
            lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
            if lo.shape != hi.shape or lo.ndim != 1 or not (np.isfinite(lo).all() and np.isfinite(hi).all()):
                raise InvalidParameterization(f"the bounds of {what} must be finite vectors of one size")
            if np.any(lo > hi):
                i = int(np.argmax(lo > hi))
                raise InvalidParameterization(f"{what}[{i}]: lower bound {lo[i]:.6g} above upper {hi[i]:.6g}")

    @property
    def lower(self) -> np.ndarray:
        """``[lo_z, lo_perp]`` (m1 + m2,)."""
        return np.concatenate([self.lo_z, self.lo_perp])

    @property
    def upper(self) -> np.ndarray:
        """``[hi_z, hi_perp]`` (m1 + m2,)."""
        return np.concatenate([self.hi_z, self.hi_perp])

    def contains(self, a_z, a_perp) -> bool:
        """Whether (a_z, a_z_perp) lies in the box."""
        a = np.concatenate([np.asarray(a_z, float), np.asarray(a_perp, float)])
        return bool(np.all((a >= self.lower) & (a <= self.upper)))

    def with_poses(self, poses) -> KinematicBox:
        """The same box with the task's poses of the certificate."""
        checked = tuple((np.asarray(q, dtype=float).copy(), np.asarray(x, dtype=float).copy())
                        for q, x in poses)
        return KinematicBox(self.lo_z, self.hi_z, self.lo_perp, self.hi_perp, checked, self.physical)


#: cameras and arms within the tolerances sampled for the start certificate
PHYSICAL_SAMPLES = 128


def physical_samples(image, camera, theta, tol: Tolerances, n: int = PHYSICAL_SAMPLES,
                     seed: int = 0) -> np.ndarray:
    """(n, m1 + m2): ``[a_z, a_z_perp]`` of ``n`` seeded cameras and arms within ``tol`` of
    the nominal ``camera`` and translations ``theta``, at the tolerances' extremes (each
    focal length and principal-point coordinate, and each translation entry, at one end of
    its interval at random; the camera rotated by the full angle about a random axis and
    moved by the full distance in a random direction), the nominal system first."""
    rng = np.random.default_rng(seed)
    theta = np.asarray(theta, dtype=float)
    out = [np.concatenate(image.coordinates(camera, theta))]
    for _ in range(n - 1):
        sign = rng.choice([-1.0, 1.0], size=4)
        K = camera.K.copy()
        K[0, 0] *= 1.0 + sign[0] * tol.focal
        K[1, 1] *= 1.0 + sign[1] * tol.focal
        K[0, 2] += sign[2] * tol.principal_point * abs(camera.fx)
        K[1, 2] += sign[3] * tol.principal_point * abs(camera.fy)
        axis, d = rng.normal(size=3), rng.normal(size=3)
        axis, ang = axis / np.linalg.norm(axis), math.radians(tol.angle_deg)
        S = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        R = (np.eye(3) + math.sin(ang) * S + (1 - math.cos(ang)) * S @ S) @ camera.rotation
        centre = camera.position + tol.position * d / np.linalg.norm(d)
        H = K @ np.hstack([R, -(R @ centre)[:, None]])
        th = theta * (1.0 + tol.translation * rng.choice([-1.0, 1.0], size=theta.shape))
        out.append(np.concatenate(image.coordinates(H, th)))
    return np.array(out)


def kinematic_box(image, camera, theta=None, tolerances: Tolerances | None = None) -> KinematicBox:
    """The :class:`KinematicBox` of ``image``'s coordinates for the nominal ``camera`` and
    translations ``theta`` (default: the URDF's) within ``tolerances`` (default
    :class:`Tolerances`): the module docstring's interval arithmetic.

    Raises:
        InvalidParameterization: the nominal camera or translations are not representable
            in the regressor's parameterisation."""
    from ..regressors.unknowns import robot_translations

    tol = Tolerances() if tolerances is None else tolerances
    if not isinstance(tol, Tolerances):
        raise InvalidTolerance("tolerances", f"must be a Tolerances, got {type(tol).__name__}")
    theta = robot_translations(image.robot) if theta is None else np.asarray(theta, dtype=float)
    p_box = _unknowns_box(image.camera, camera_matrix_box(camera, tol), "camera matrix H")
    t_box = _unknowns_box(image.kinematics, translation_box(theta, tol), "translations theta")
    (z_lo, z_hi), (p_lo, p_hi) = image.base_value_box(p_box, t_box)
    return KinematicBox(z_lo, z_hi, p_lo, p_hi, physical=physical_samples(image, camera, theta, tol))


@kernel
def clip_box(a: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> int:
    """Clip ``a`` into ``[lo, hi]`` in place (the projection onto the box in a diagonal
    ``Gamma^-1`` metric); returns how many entries moved (0: it was inside)."""
    moved = 0
    for i in range(a.size):
        if a[i] < lo[i]:
            a[i] = lo[i]
            moved += 1
        elif a[i] > hi[i]:
            a[i] = hi[i]
            moved += 1
    return moved
