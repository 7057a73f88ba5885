"""Camera x kinematics regressors of Property 1 (eqs. 5-10, 20, 26).

With H(p) = H_0 + sum_j p_j H_j and theta(t) = theta_0 + sum_m t_m Theta_m
(:mod:`visadapt.regressors.unknowns`), write P_0 = T_0 = 1. The depth and the depth-rate-independent
Jacobian of feature k are sums over *monomials* P_j T_m:

.. math::
    z_k(q)                = \\sum_{j,m} P_j T_m\\, [d_{3,j}^T A_k(q)_{:,m} + b_{3,j} [m = 0]]
    J^\\perp_{z,k}(q) \\xi = \\sum_{j,m} P_j T_m\\, \\bar D_j\\, JA_k(q)_{:,:,m} \\xi

The monomial (0, 0) is known. Every other monomial whose coefficient is not identically
zero is a candidate; dependent candidates (e.g. two constants) are folded into a base set
numerically (seeded random configurations, order-preserving column choice). The kept
monomials, in the order t-only, p-only, products (t-major), are a_z and a_z_perp:

.. math::
    z(q) \\phi = z_0 \\phi + Y_z(q, \\phi) a_z,\\quad
    \\dot z \\phi = \\bar Y_z(q, \\dot q, \\phi) a_z \\;(+\\text{known}),\\quad
    J_z^\\perp(q)\\xi = J_0^\\perp \\xi + Y_z^\\perp(q, \\xi) a_z^\\perp      (eqs. 7-10)

For the paper's declaration this gives exactly a_z = [l2, l3, d_C] and
a_z_perp = [f beta l2, f beta l3].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._numerics.rank import independent_columns
from ..camera.pinhole import PinholeCamera
from ..errors import InvalidParameterization
from ..model.robot import RobotModel
from .kinematic import KinematicRegressor
from .unknowns import AffineParameterization, robot_translations


@dataclass(frozen=True)
class LawImageConstants:
    """Constant weights of the image model in the law kernels' layout (K = 3M), see
    :meth:`ImageRegressor.law_constants`.

    Attributes:
        Ez: (K, m1) and ez0: (K,): the depth weights ``cz = Ez a_z + ez0`` [m per unit].
        bz_row: (m1,) and bz0: the depth offset ``bz = bz_row @ a_z + bz0`` [m].
        Ep: (2, K, m2) and ep0: (2, K): the image-row weights ``cp[r] = Ep[r] a_perp + ep0[r]``.
    """

    Ez: np.ndarray
    ez0: np.ndarray
    bz_row: np.ndarray
    bz0: float
    Ep: np.ndarray
    ep0: np.ndarray

    def args(self) -> tuple:
        """The fields in order, as the law kernels take them."""
        return self.Ez, self.ez0, self.bz_row, self.bz0, self.Ep, self.ep0


@dataclass(frozen=True)
class ImageTerms:
    """Configuration-dependent coefficients of one evaluation (N feature points, n DOF).

    ``z_k = z0[k] + cz[k] @ a_z``; ``J_z,k = Jz0[k] + JzY[k] @ a_z``;
    ``J_perp,k = Jp0[k] + JpY[k] @ a_perp``; the ``d*`` arrays are time derivatives along the
    joint velocity passed to :meth:`ImageRegressor.evaluate` (None without it).
    """

    z0: np.ndarray  # (N,)
    cz: np.ndarray  # (N, m1)
    Jz0: np.ndarray  # (N, n)
    JzY: np.ndarray  # (N, n, m1)
    Jp0: np.ndarray  # (N, 2, n)
    JpY: np.ndarray  # (N, 2, n, m2)
    dJz0: np.ndarray | None = None
    dJzY: np.ndarray | None = None
    dJp0: np.ndarray | None = None
    dJpY: np.ndarray | None = None


class ImageRegressor:
    """Depth and image-Jacobian regressors for a robot, its features and a camera structure.

    Args:
        robot: arm with feature points.
        camera: affine parameterisation of H (:func:`visadapt.regressors.unknowns.camera_generic`,
            :func:`~visadapt.regressors.unknowns.camera_declared`, or your own).
        kinematics: affine parameterisation of theta (``(n_blocks, 3)``).
        samples: random configurations used to find the base monomials.
        seed: seed of those configurations.
        rtol: relative tolerance of the column-independence test.

    Attributes:
        names_z, names_perp: names of the entries of a_z (m1) and a_z_perp (m2).
        candidates_z, candidates_perp: the structurally possible monomials before reduction.
    """

    def __init__(
        self,
        robot: RobotModel,
        camera: AffineParameterization,
        kinematics: AffineParameterization,
        samples: int = 40,
        seed: int = 0,
        rtol: float = 1e-8,
    ):
        theta0 = robot_translations(robot)
        if camera.offset.shape != (3, 4):
            raise InvalidParameterization(f"camera parameterisation must be of H (3x4), got {camera.offset.shape}")
        if kinematics.offset.shape != theta0.shape:
            raise InvalidParameterization(
                f"kinematic parameterisation must be of theta {theta0.shape}, got "
                f"{kinematics.offset.shape}"
            )
        self.robot = robot
        self.camera = camera
        self.kinematics = kinematics
        self.n = robot.nv
        self.N = robot.n_features
        P, T = camera.size, kinematics.size
        Hs = np.concatenate([camera.offset[None], camera.basis])  # (1+P, 3, 4)
        self._d3 = Hs[:, 2, :3]
        self._b3 = Hs[:, 2, 3]
        self._Dbar = Hs[:, :2, :3]
        columns = np.concatenate([kinematics.offset[None], kinematics.basis])  # (1+T, nb, 3)
        self.kin = KinematicRegressor(robot, columns.transpose(1, 2, 0))

        # candidate monomials in preference order: t-only, p-only, products (t-major)
        order = [(0, m) for m in range(1, T + 1)]
        order += [(j, 0) for j in range(1, P + 1)]
        order += [(j, m) for m in range(1, T + 1) for j in range(1, P + 1)]
        pn = ("1",) + camera.names
        tn = ("1",) + kinematics.names
        names = [tn[m] if j == 0 else pn[j] if m == 0 else f"{pn[j]}*{tn[m]}" for j, m in order]
        jj = np.array([o[0] for o in order], dtype=int)
        mm = np.array([o[1] for o in order], dtype=int)

        # sample the coefficients of every candidate
        rng = np.random.default_rng(seed)
        Sz, Sp = [], []
        for _ in range(samples):
            q = robot.random_configuration(rng)
            A, JA, _ = self.kin.compute(q)
            Sz.append(self._cz(A, jj, mm))  # (N, C)
            Sp.append(self._jp(JA, jj, mm).reshape(-1, len(order)) if order else np.zeros((1, 0)))
        Sz = np.concatenate(Sz, axis=0)
        Sp = np.concatenate(Sp, axis=0)
        kz, fold_z = independent_columns(Sz, rtol)
        kp, fold_p = independent_columns(Sp, rtol)
        nz_z = np.linalg.norm(Sz, axis=0) > rtol * max(np.linalg.norm(Sz, axis=0).max(initial=0), 1e-300)
        nz_p = np.linalg.norm(Sp, axis=0) > rtol * max(np.linalg.norm(Sp, axis=0).max(initial=0), 1e-300)
        self.candidates_z = tuple(n for n, keep in zip(names, nz_z, strict=True) if keep)
        self.candidates_perp = tuple(n for n, keep in zip(names, nz_p, strict=True) if keep)
        self._order_j, self._order_m = jj, mm
        self._fold_z, self._fold_p = fold_z, fold_p
        self.names_z = tuple(names[i] for i in kz)
        self.names_perp = tuple(names[i] for i in kp)
        self._jz, self._mz = jj[kz], mm[kz]
        self._jp_, self._mp = jj[kp], mm[kp]
        self._build_contraction()
        self._law = None

    def _build_contraction(self) -> None:
        """One constant matrix C (3M x n_cols) so that every coefficient is a column of
        ``JA @ C``: [Jz0 | JzY (m1) | Jp0 row 0 | Jp0 row 1 | JpY row 0 (m2) | JpY row 1 (m2)]."""
        M = self.kin.M
        m1, m2 = len(self._jz), len(self._jp_)
        C = np.zeros((3, M, 3 + m1 + 2 * m2))
        C[:, 0, 0] = self._d3[0]
        C[:, self._mz, 1 + np.arange(m1)] = self._d3[self._jz].T
        C[:, 0, 1 + m1] = self._Dbar[0, 0]
        C[:, 0, 2 + m1] = self._Dbar[0, 1]
        o = 3 + m1
        C[:, self._mp, o + np.arange(m2)] = self._Dbar[self._jp_, 0].T
        C[:, self._mp, o + m2 + np.arange(m2)] = self._Dbar[self._jp_, 1].T
        self._C = C.reshape(3 * M, -1)
        self._Cz = np.ascontiguousarray(self._C[:, : 1 + m1])
        self._bz = np.concatenate([[self._b3[0]], self._b3[self._jz] * (self._mz == 0)])
        self._slices = (slice(0, 1), slice(1, 1 + m1), slice(1 + m1, 3 + m1),
                        slice(3 + m1, 3 + m1 + 2 * m2))

    def law_constants(self) -> LawImageConstants:
        """The constants of the controllers' law kernels (built once).

        With K = 3M and the flat layout ``column * 3 + xyz`` of
        :func:`visadapt.regressors.kinematic.feature_kinematics`, the depth and the
        depth-rate-independent Jacobian of feature k are
        ``z_k = A_k @ cz + bz``, ``J_z,k = JA_k @ cz`` and ``J_perp,k[r] = JA_k @ cp[r]``, with
        the weights ``cz = Ez a_z + ez0``, ``bz = bz_row @ a_z + bz0`` and
        ``cp[r] = Ep[r] a_perp + ep0[r]``: the columns of the contraction ``_C`` contracted
        with the estimates first, so every coefficient is unchanged (eqs. 5-10).
        """
        if self._law is None:
            self._law = self._build_law_constants()
        return self._law

    def _build_law_constants(self) -> LawImageConstants:
        M = self.kin.M
        K = 3 * M
        m1, m2 = self.m1, self.m2
        Ct = self._C.reshape(3, M, -1).transpose(1, 0, 2).reshape(K, -1)  # rows column*3+xyz
        o = 3 + m1
        Ep = np.stack([Ct[:, o:o + m2], Ct[:, o + m2:o + 2 * m2]])  # (2, K, m2)
        return LawImageConstants(
            Ez=np.ascontiguousarray(Ct[:, 1:1 + m1]), ez0=np.ascontiguousarray(Ct[:, 0]),
            bz_row=np.ascontiguousarray(self._bz[1:]), bz0=float(self._bz[0]),
            Ep=np.ascontiguousarray(Ep),
            ep0=np.ascontiguousarray(np.stack([Ct[:, 1 + m1], Ct[:, 2 + m1]])))

    # -- sizes and coordinates ------------------------------------------------------------------
    @property
    def m1(self) -> int:
        """Dimension of a_z."""
        return len(self.names_z)

    @property
    def m2(self) -> int:
        """Dimension of a_z_perp."""
        return len(self.names_perp)

    def coordinates(self, camera: PinholeCamera | np.ndarray, theta: np.ndarray | None = None):
        """(a_z, a_z_perp) of a camera (or its H) and translations theta (default: URDF's).

        Works for the true values and for estimates alike: the unknowns p, t are read off
        by the affine parameterisations, and the base vectors are ``fold @ monomials``.
        """
        H = camera.H if isinstance(camera, PinholeCamera) else np.asarray(camera, dtype=float)
        theta = robot_translations(self.robot) if theta is None else np.asarray(theta, float)
        return self.base_values(self.camera.coordinates(H, "camera matrix H"),
                                self.kinematics.coordinates(theta, "translations theta"))

    def base_values(self, p, t):
        """(a_z, a_z_perp) from the unknowns themselves: camera p (P,), kinematics t (T,)."""
        p = np.concatenate([[1.0], np.asarray(p, dtype=float)])
        t = np.concatenate([[1.0], np.asarray(t, dtype=float)])
        if p.size != self.camera.size + 1 or t.size != self.kinematics.size + 1:
            raise InvalidParameterization(
                f"expected {self.camera.size} camera and {self.kinematics.size} kinematic unknowns"
            )
        mono = p[self._order_j] * t[self._order_m]
        return self._fold_z @ mono, self._fold_p @ mono

    def base_value_box(self, p_box, t_box):
        """Intervals containing (a_z, a_z_perp) for every camera unknown p in ``p_box`` and
        kinematic unknown t in ``t_box`` (each ``(lo, hi)``): interval arithmetic, exact for
        each monomial ``p_j t_m`` (a product of two independent intervals) and an outer bound
        for the folded sums ``fold @ monomials`` (midpoint ``fold @ c``, radius ``|fold| @ r``).

        Returns:
            ``((z_lo, z_hi), (perp_lo, perp_hi))``."""
        p_lo, p_hi = (np.concatenate([[1.0], np.asarray(v, dtype=float)]) for v in p_box)
        t_lo, t_hi = (np.concatenate([[1.0], np.asarray(v, dtype=float)]) for v in t_box)
        if p_lo.size != self.camera.size + 1 or t_lo.size != self.kinematics.size + 1:
            raise InvalidParameterization(
                f"expected {self.camera.size} camera and {self.kinematics.size} kinematic intervals")
        a, b = (p_lo[self._order_j], p_hi[self._order_j]), (t_lo[self._order_m], t_hi[self._order_m])
        ends = np.array([a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]])
        c, r = 0.5 * (ends.max(0) + ends.min(0)), 0.5 * (ends.max(0) - ends.min(0))
        z_c, z_r = self._fold_z @ c, np.abs(self._fold_z) @ r
        p_c, p_r = self._fold_p @ c, np.abs(self._fold_p) @ r
        return (z_c - z_r, z_c + z_r), (p_c - p_r, p_c + p_r)

    # -- evaluation ----------------------------------------------------------------------------
    def _cz(self, A, jj, mm):
        return np.einsum("sa,kas->ks", self._d3[jj], A[:, :, mm]) + self._b3[jj] * (mm == 0)

    def _jp(self, JA, jj, mm):
        return np.einsum("sra,kias->kris", self._Dbar[jj], JA[:, :, :, mm])

    def _split(self, Jall: np.ndarray):
        """Columns of ``JA @ C`` -> (J_z0 (N,n), JzY (N,n,m1), Jp0 (N,2,n), JpY (N,2,n,m2))."""
        N, n = self.N, self.n
        s0, s1, s2, s3 = self._slices
        J3 = Jall.reshape(N, n, -1)
        return (J3[:, :, 0], J3[:, :, s1], J3[:, :, s2].transpose(0, 2, 1),
                J3[:, :, s3].reshape(N, n, 2, -1).transpose(0, 2, 1, 3))

    def evaluate(self, q, dq=None) -> ImageTerms:
        """All coefficients at configuration q (nq,); time derivatives along dq (nv,) if given.

        One forward-kinematics/Jacobian call, then one matrix product per derivative order.
        """
        A, JA, dJA = self.kin.compute(np.asarray(q, dtype=float),
                                      None if dq is None else np.asarray(dq, dtype=float))
        zc = A.reshape(self.N, -1) @ self._Cz + self._bz
        Jz0, JzY, Jp0, JpY = self._split(JA.reshape(self.N * self.n, -1) @ self._C)
        if dJA is None:
            return ImageTerms(zc[:, 0], zc[:, 1:], Jz0, JzY, Jp0, JpY)
        dJz0, dJzY, dJp0, dJpY = self._split(dJA.reshape(self.N * self.n, -1) @ self._C)
        return ImageTerms(zc[:, 0], zc[:, 1:], Jz0, JzY, Jp0, JpY, dJz0, dJzY, dJp0, dJpY)


# -- regressors and estimated quantities from ImageTerms ---------------------------------------
# phi, psi, x, x_d: stacked image vectors (2N,) [px]; xi: joint-space vector (n,) [rad/s]


def _pairs(v: np.ndarray) -> np.ndarray:
    return np.asarray(v, dtype=float).reshape(-1, 2)


def Y_z(terms: ImageTerms, phi) -> np.ndarray:
    """Y_z(q, phi) (2N x m1) with z(q) phi = z0 phi + Y_z a_z (eq. 7; per point stacked)."""
    return (_pairs(phi)[:, :, None] * terms.cz[:, None, :]).reshape(2 * terms.cz.shape[0], terms.cz.shape[1])


def Y_z_bar(terms: ImageTerms, xi, phi) -> np.ndarray:
    """Ybar_z(q, xi, phi) (2N x m1) with (J_z(q) xi) phi = (Jz0 xi) phi + Ybar_z a_z (eqs. 8-9)."""
    rate = np.einsum("kis,i->ks", terms.JzY, xi)
    return (_pairs(phi)[:, :, None] * rate[:, None, :]).reshape(2 * rate.shape[0], rate.shape[1])


def Y_z_perp(terms: ImageTerms, xi) -> np.ndarray:
    """Y_z_perp(q, xi) (2N x m2) with J_z_perp(q) xi = Jp0 xi + Y_z_perp a_z_perp (eq. 10)."""
    return np.einsum("kris,i->krs", terms.JpY, xi).reshape(2 * terms.JpY.shape[0], terms.JpY.shape[3])


def Y_z_star(terms: ImageTerms, xi, phi, psi) -> np.ndarray:
    """Y_z*(q, xi, phi, psi) = Y_z(q, psi) + 1/2 Ybar_z(q, xi, phi) (eq. 26)."""
    return Y_z(terms, psi) + 0.5 * Y_z_bar(terms, xi, phi)


def depth(terms: ImageTerms, a_z) -> np.ndarray:
    """z_k(q) (N,) [m] for parameters a_z (true or estimated: then z_hat)."""
    return terms.z0 + terms.cz @ a_z


def J_z(terms: ImageTerms, a_z) -> np.ndarray:
    """Depth Jacobians J_z,k(q) (N x n) [m/rad] (eq. 6)."""
    return terms.Jz0 + terms.JzY @ a_z


def J_perp(terms: ImageTerms, a_perp) -> np.ndarray:
    """Depth-rate-independent Jacobians J_z_perp,k(q) (N x 2 x n) [px m/rad] (eq. 5)."""
    return terms.Jp0 + terms.JpY @ a_perp


def J_star(terms: ImageTerms, x, x_d, a_z, a_perp) -> np.ndarray:
    """J* = J_z_perp - 1/2 (x + x_d) J_z (2N x n) [px m/rad] (eq. 20); with estimates, J*^."""
    mid = 0.5 * (_pairs(x) + _pairs(x_d))
    return (J_perp(terms, a_perp) - mid[:, :, None] * J_z(terms, a_z)[:, None, :]).reshape(
        -1, terms.JzY.shape[1]
    )


def image_jacobian(terms: ImageTerms, x, a_z, a_perp) -> np.ndarray:
    """J(q, x)/z: the map dq -> dx of eq. 4, (2N x n) [px/rad], for true a_z, a_perp."""
    z = depth(terms, a_z)
    J = J_perp(terms, a_perp) - _pairs(x)[:, :, None] * J_z(terms, a_z)[:, None, :]
    return (J / z[:, None, None]).reshape(2 * terms.JzY.shape[0], terms.JzY.shape[1])


def depth_rate(terms: ImageTerms, dq, a_z, da_z) -> np.ndarray:
    """d/dt z_hat = J_z_hat dq + cz da_z (N,) [m/s], along dq with estimate rate da_z."""
    return J_z(terms, a_z) @ dq + terms.cz @ da_z


def J_star_rate(terms: ImageTerms, x, x_d, dx, dx_d, a_z, a_perp, da_z, da_perp) -> np.ndarray:
    """d/dt J*^ (2N x n) along the trajectory, including the estimate rates (needed by eq. 23).

    Requires ``terms`` evaluated with the joint velocity dq (time derivatives along it).
    """
    if terms.dJzY is None:
        raise InvalidParameterization("J_star_rate needs terms evaluated with dq")
    dJz = terms.dJz0 + terms.dJzY @ a_z + terms.JzY @ da_z
    dJp = terms.dJp0 + terms.dJpY @ a_perp + terms.JpY @ da_perp
    mid = 0.5 * (_pairs(x) + _pairs(x_d))
    dmid = 0.5 * (_pairs(dx) + _pairs(dx_d))
    out = dJp - dmid[:, :, None] * J_z(terms, a_z)[:, None, :] - mid[:, :, None] * dJz[:, None, :]
    return out.reshape(2 * terms.JzY.shape[0], terms.JzY.shape[1])


def J_star_rate_from_estimates(terms: ImageTerms, x, x_d, da_z, da_perp) -> np.ndarray:
    """The part of d/dt J*^ due to the estimate rates only (2N x n): dJ*^/da . da."""
    mid = 0.5 * (_pairs(x) + _pairs(x_d))
    out = terms.JpY @ da_perp - mid[:, :, None] * (terms.JzY @ da_z)[:, None, :]
    return out.reshape(2 * terms.JzY.shape[0], terms.JzY.shape[1])
