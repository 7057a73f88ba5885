"""Feature positions linear in the translations: r_k(q) = W_k(q) theta (architecture §1).

For a fixed set of columns ``Theta = [theta_0, Theta_1, ..., Theta_T]`` (the known part and
one direction per unknown translation entry, see :mod:`visadapt.regressors.unknowns`), this module
evaluates, for every feature point k,

* ``A_k(q) = W_k(q) Theta``                        (3 x M)        positions [m]
* ``JA_k(q)``, with ``d/dt A_k = JA_k(q) dq``      (3 x n x M)    Jacobians [m/rad]
* ``dJA_k(q, dq) = d/dt JA_k`` along dq            (3 x n x M)    [m/(rad s)]

The Jacobian of a column is the geometric one: joint i moves every vector placed after it,
so ``JA[:, i, m] = axis_i x L_{i,m}`` with ``L_{i,m}`` the sum of the rotated translations
downstream of joint i (a reverse cumulative sum), and its time variation follows from
``d/dt axis_i = omega_parent(i) x axis_i`` and ``d/dt (R_b theta_b) = omega_b x R_b theta_b``.
All joint axes come from one ``pin.computeJointJacobians`` call (world frame).

:meth:`KinematicRegressor.fused` is the controllers' hot path (same quantities, other layout):
``pin.computeJointKinematicRegressor`` delivers every ``R_parent(i) R_i^0`` in one call, one
constant matrix turns them into the positions, the downstream sums ``L`` and the joint axes,
and the time variation uses ``d/dt JA_i = omega_i x JA_i + axis_i x sum_{j > i} dq_j JA_j``
(``omega_i = sum_{j <= i} dq_j axis_j``, serial chain), so it needs no second Pinocchio call.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .._numerics.absent import absent
from .._numerics.jit import compiled_as, kernel
from .._numerics.linalg import SKEW_T, bmatmul, csr, prefix_sums, skew_transposed, smm, suffix_sums
from ..model.robot import RobotModel
from .unknowns import translation_blocks


def skew_stack(v: np.ndarray) -> np.ndarray:
    """Skew matrices S(v_i) (..., 3, 3) of vectors (..., 3): S(a) b = a x b."""
    return -(v @ SKEW_T).reshape(*v.shape[:-1], 3, 3)


@kernel
def feature_kinematics(Kr, R_ee, BigT, indptr, indices, values, n_points, n_joints, dq,
                       with_rate):
    """Feature kinematics in the controllers' layout, from one Pinocchio kinematic regressor.

    Args:
        Kr: ``pin.computeJointKinematicRegressor(..., LOCAL_WORLD_ALIGNED)`` (6, 6 (nj - 1)):
            its rows 0-2 hold every joint rotation ``R_parent(j) R0_j`` (world axes).
        R_ee: rotation of the end-effector joint (3, 3).
        BigT, indptr, indices, values: constant (built by
            :meth:`KinematicRegressor.fused_available`; dense and CSR) mapping the rotations to
            the downstream sums L, the positions A and the joint axes.
        n_points: N; n_joints: n (the chain); dq: joint velocity (n,) [rad/s];
            with_rate: compute the time derivatives along dq.

    Returns:
        ``(A, JA, dJA, dA)``: positions A (N, n_w) [m], Jacobians JA (N, n, n_w) [m/rad] with
        ``d/dt A_k = dq @ JA_k``, their time derivatives dJA (N, n, n_w) and ``dA = dq @ JA``
        (N, n_w) (both empty without ``with_rate``). ``n_w = 3 M`` and the flat index is
        ``column * 3 + xyz``. The time variation uses
        ``d/dt JA_i = omega_i x JA_i + axis_i x sum_{j > i} dq_j JA_j`` with
        ``omega_i = sum_{j <= i} dq_j axis_j`` (serial chain).
    """
    m = n_joints
    Q0 = Kr.shape[1]
    rawT = np.empty((Q0 + 3, 3))
    rawT[:Q0] = Kr[:3].T
    rawT[Q0:] = R_ee.T
    out = smm(BigT, indptr, indices, values, rawT)
    NM = (out.shape[0] - m) // (m + 1)  # N * M rows per joint, and for A
    n_w = 3 * NM // n_points
    L = np.ascontiguousarray(out[:m * NM]).reshape((m, NM, 3))
    A = np.ascontiguousarray(out[m * NM:(m + 1) * NM]).reshape((n_points, n_w))
    axes = np.ascontiguousarray(out[(m + 1) * NM:])
    ST = skew_transposed(axes)  # rows: L @ S(axis)^T = axis x L
    JAm = bmatmul(L, ST)  # (m, N M, 3): joint i moves everything placed after it
    JA = np.ascontiguousarray(JAm.reshape((m, n_points, n_w)).transpose(1, 0, 2))
    if not with_rate:
        return A, JA, np.empty((n_points, 0, n_w)), np.empty((n_points, 0))
    W = (dq.reshape((m, 1)) * JAm.reshape((m, NM * 3)))
    U = suffix_sums(W).reshape((m + 1, NM, 3))  # sum_{j > i} dq_j JA_j; last row: JA dq
    STw = skew_transposed(prefix_sums(dq.reshape((m, 1)) * axes))  # S(omega_i)^T
    dJAm = bmatmul(JAm, STw) + bmatmul(np.ascontiguousarray(U[:m]), ST)
    dJA = np.ascontiguousarray(dJAm.reshape((m, n_points, n_w)).transpose(1, 0, 2))
    return A, JA, dJA, np.ascontiguousarray(U[m]).reshape((n_points, n_w))



@compiled_as(feature_kinematics)
def _feature_kinematics_loops(Kr, R_ee, BigT, indptr, indices, values, n_points, n_joints, dq,
                              with_rate):
    """:func:`feature_kinematics` for the compiled backend: the same products as loops over
    the sparse constant and the cross products, with five allocations instead of ~20
    (tests/test_backends.py compares the two)."""
    m, Q0, rows = n_joints, Kr.shape[1], BigT.shape[0]
    out = np.zeros((rows, 3))  # BigT @ [Kr[:3].T; R_ee.T]
    for i in range(rows):
        for t in range(indptr[i], indptr[i + 1]):
            value, p = values[t], indices[t]
            if p < Q0:
                for c in range(3):
                    out[i, c] += value * Kr[c, p]
            else:
                for c in range(3):
                    out[i, c] += value * R_ee[c, p - Q0]
    NM = (rows - m) // (m + 1)
    M = NM // n_points
    n_w = 3 * M
    A = np.empty((n_points, n_w))
    JA = np.empty((n_points, m, n_w))
    for r in range(NM):
        k, f = r // M, 3 * (r % M)
        for c in range(3):
            A[k, f + c] = out[m * NM + r, c]
    ax = out[(m + 1) * NM:]
    for i in range(m):  # joint i moves everything placed after it: axis_i x L_i
        a0, a1, a2 = ax[i, 0], ax[i, 1], ax[i, 2]
        for r in range(NM):
            k, f = r // M, 3 * (r % M)
            l0, l1, l2 = out[i * NM + r, 0], out[i * NM + r, 1], out[i * NM + r, 2]
            JA[k, i, f] = a1 * l2 - a2 * l1
            JA[k, i, f + 1] = a2 * l0 - a0 * l2
            JA[k, i, f + 2] = a0 * l1 - a1 * l0
    if not with_rate:
        return A, JA, np.empty((n_points, 0, n_w)), np.empty((n_points, 0))
    omega = np.empty((m, 3))  # omega_i = sum_{j <= i} dq_j axis_j
    for c in range(3):
        acc = 0.0
        for i in range(m):
            acc += dq[i] * ax[i, c]
            omega[i, c] = acc
    dJA = np.empty((n_points, m, n_w))
    U = np.zeros((n_points, n_w))  # running sum_{j > i} dq_j JA_j; at the end JA dq
    for i in range(m - 1, -1, -1):
        w0, w1, w2 = omega[i, 0], omega[i, 1], omega[i, 2]
        a0, a1, a2 = ax[i, 0], ax[i, 1], ax[i, 2]
        for k in range(n_points):
            for f in range(0, n_w, 3):
                j0, j1, j2 = JA[k, i, f], JA[k, i, f + 1], JA[k, i, f + 2]
                u0, u1, u2 = U[k, f], U[k, f + 1], U[k, f + 2]
                dJA[k, i, f] = w1 * j2 - w2 * j1 + a1 * u2 - a2 * u1
                dJA[k, i, f + 1] = w2 * j0 - w0 * j2 + a2 * u0 - a0 * u2
                dJA[k, i, f + 2] = w0 * j1 - w1 * j0 + a0 * u1 - a1 * u0
                U[k, f] = u0 + dq[i] * j0
                U[k, f + 1] = u1 + dq[i] * j1
                U[k, f + 2] = u2 + dq[i] * j2
    return A, JA, dJA, U


class KinematicRegressor:
    """Evaluates ``A_k``, ``JA_k`` and ``dJA_k`` for a robot and fixed theta-columns.

    Layout (chosen so one matrix product contracts everything with the camera side):
    ``A`` is (N, 3, M), ``JA`` and ``dJA`` are (N, n, 3, M) (feature, joint velocity index,
    xyz, column).

    Args:
        robot: the arm and its feature points.
        columns: ``(n_blocks, 3, M)`` theta directions (e.g. ``[theta_0, Theta_1, ...]``).
    """

    def __init__(self, robot: RobotModel, columns: np.ndarray):
        self.robot = robot
        self.model = robot.model
        self.data = self.model.createData()
        blocks = translation_blocks(robot)
        self.n_chain = m = len(robot.chain)
        self.n_features = robot.n_features
        cols = np.asarray(columns, dtype=float)
        if cols.shape[:2] != (len(blocks), 3):
            raise ValueError(f"columns must be ({len(blocks)}, 3, M), got {cols.shape}")
        self.columns = np.ascontiguousarray(cols)
        self.M = cols.shape[2]
        self.rotation_joints = [b.rotation_joint for b in blocks]
        # velocity index of each chain joint (1-DOF revolute, checked by load_robot)
        self.chain_v = np.array([self.model.joints[j].idx_v for j in robot.chain], dtype=int)
        self.nv = self.model.nv
        self.full_chain = bool(m == self.nv and np.array_equal(self.chain_v, np.arange(m)))
        self._R = np.empty((len(blocks), 3, 3))
        self._oMi = self.data.oMi
        self._fz = None  # constants of the fused path, built on first use

    # -- fused hot path ------------------------------------------------------------------------
    def fused_available(self) -> bool:
        """Whether :meth:`fused` can serve this robot (a full serial chain of 1-DOF joints)."""
        if self._fz is None:
            self._fz = self._fused_setup()
        return self._fz is not False

    def _fused_setup(self):
        """Constants of :func:`feature_kinematics`, checked against :meth:`compute`; False if
        this robot is not a full serial chain of 1-DOF revolute joints."""
        model, robot = self.model, self.robot
        m, M, N = self.n_chain, self.M, self.n_features
        if not self.full_chain or m < 1:
            return False
        ee = robot.ee_joint
        chain = list(robot.chain)
        if chain[-1] != ee or any(model.joints[j].nv != 1 for j in chain):
            return False
        if any(int(model.parents[j]) != (chain[i - 1] if i else 0) for i, j in enumerate(chain)):
            return False
        Q0 = 6 * (model.njoints - 1)
        NM = N * M
        # rows: L (joint i, point k, column), A (point k, column), axes (joint i)
        BigT = np.zeros(((m + 1) * NM + m, Q0 + 3))
        data0 = model.createData()
        pin.forwardKinematics(model, data0, pin.neutral(model))
        cols = self.columns  # (nb, 3, M)
        coef, start = [], []
        for b, j in enumerate(chain):  # V_b = (R_par(j) R0_j) (R0_j^T cols_b)
            coef.append(model.jointPlacements[j].rotation.T @ cols[b])
            start.append(6 * (j - 1))
        for k in range(N):  # V_f = R_ee cols_f
            coef.append(cols[m + k])
            start.append(Q0)
        for k in range(N):
            for i in range(m + 1):  # i = m: the position A_k (every chain block)
                blocks = [b for b in range(m) if b > i] if i < m else list(range(m))
                blocks.append(m + k)
                r0 = (i * N + k) * M
                for b in blocks:
                    BigT[r0:r0 + M, start[b]:start[b] + 3] += coef[b].T
        for i, j in enumerate(chain):  # axis_i = (R_par(j) R0_j) a_j (a_j: local axis)
            S = np.asarray(data0.joints[j].S).reshape(6)
            if np.linalg.norm(S[:3]) > 1e-12 or abs(np.linalg.norm(S[3:]) - 1.0) > 1e-9:
                return False  # not a unit revolute axis
            BigT[(m + 1) * NM + i, 6 * (j - 1):6 * (j - 1) + 3] = S[3:]
        self._fz = fz = {"BigT": BigT, "csr": csr(BigT), "ee": ee, "n_points": N,
                         "lwa": pin.ReferenceFrame.LOCAL_WORLD_ALIGNED}
        # raw()'s arguments, bound once (data.oMi[ee] is a live reference into data)
        self._raw_args = (model, self.data, ee, fz["lwa"], self._oMi[ee])
        # self-check against the reference implementation at a few configurations
        rng = np.random.default_rng(12345)
        for _ in range(3):
            q = robot.random_configuration(rng)
            dq = rng.standard_normal(self.nv)
            A, JA, dJA = self.compute(q, dq)
            A2, JA2, dJA2, dA = self.fused(q, dq)
            dA_ref = np.einsum("kiam,i->kma", JA, dq).reshape(N, -1)
            scale = max(1.0, float(np.abs(JA).max()), float(np.abs(dJA).max()))
            err = max(float(np.abs(A2 - self.to_fused_layout(A)).max()),
                      float(np.abs(JA2 - self.to_fused_layout(JA)).max()),
                      float(np.abs(dJA2 - self.to_fused_layout(dJA)).max()),
                      float(np.abs(dA - dA_ref).max()))
            if not err <= 1e-10 * scale:
                self._fz = False
                return False
        return fz

    @staticmethod
    def to_fused_layout(arr: np.ndarray) -> np.ndarray:
        """(N, 3, M) -> (N, 3M) or (N, n, 3, M) -> (N, n, 3M): the flat index
        ``column * 3 + xyz`` of :func:`feature_kinematics` (a contiguous copy)."""
        sh = arr.shape
        return np.ascontiguousarray(np.swapaxes(arr, -1, -2)).reshape(*sh[:-2], sh[-1] * 3)

    def raw(self, q: np.ndarray):
        """The Pinocchio part of :meth:`fused`: ``(Kr, R_ee)`` at q (check
        :meth:`fused_available` first)."""
        model, data, ee, lwa, oMee = self._raw_args
        pin.computeJointJacobians(model, data, q)
        return pin.computeJointKinematicRegressor(model, data, ee, lwa), oMee.rotation

    def fused(self, q: np.ndarray, dq: np.ndarray | None = None):
        """``(A, JA, dJA, dA)`` of :func:`feature_kinematics` at q, along dq (plain numpy;
        the controllers call the kernel of their backend on :meth:`raw`). Falls back to
        :meth:`compute` in that layout for robots :meth:`fused_available` rejects."""
        dq_ = absent() if dq is None else dq
        if self.fused_available():
            fz = self._fz
            Kr, R_ee = self.raw(q)
            return feature_kinematics(Kr, R_ee, fz["BigT"], *fz["csr"], fz["n_points"],
                                      self.n_chain, dq_, dq is not None)
        A, JA, dJA = self.compute(q, dq)
        N = self.n_features
        A, JA = self.to_fused_layout(A), self.to_fused_layout(JA)
        if dJA is None:
            return A, JA, np.empty((N, 0, A.shape[1])), np.empty((N, 0))
        return A, JA, self.to_fused_layout(dJA), np.einsum("i,kij->kj", dq, JA)

    def compute(self, q: np.ndarray, dq: np.ndarray | None = None):
        """Return ``(A, JA, dJA)``: (N, 3, M), (N, n, 3, M), (N, n, 3, M) (dJA None w/o dq).

        Runs forward kinematics and joint Jacobians once (``pin.computeJointJacobians``).
        """
        pin.computeJointJacobians(self.model, self.data, q)
        R, oMi = self._R, self._oMi
        for b, j in enumerate(self.rotation_joints):
            R[b] = oMi[j].rotation
        m = self.n_chain
        V = R @ self.columns  # rotated translations (nb, 3, M)
        Vc, Vf = V[:m], V[m:]
        # rc[i] = sum_{j >= i} Vc[j]; L_chain[i] = rc[i + 1]: what joint i moves, placed after it
        rc = np.cumsum(Vc[::-1], axis=0)[::-1]
        L_chain = np.concatenate([rc[1:], np.zeros((1, 3, self.M))])
        L = L_chain[None] + Vf[:, None]  # (N, m, 3, M)
        axes = self.data.J[3:6, self.chain_v].T  # (m, 3) world joint axes
        S_axes = skew_stack(axes)
        A = rc[0][None] + Vf
        JA = S_axes @ L  # (N, m, 3, M)
        if dq is None:
            return A, self._scatter(JA), None
        omega_inc = np.cumsum(axes * dq[self.chain_v][:, None], axis=0)  # frame of chain joint i
        omega_parent = np.concatenate([np.zeros((1, 3)), omega_inc[:-1]])
        S_par = skew_stack(omega_parent)
        dVc = S_par @ Vc  # block j rotates with chain joint j - 1
        dVf = skew_stack(omega_inc[-1]) @ Vf
        drc = np.cumsum(dVc[::-1], axis=0)[::-1]
        dL = np.concatenate([drc[1:], np.zeros((1, 3, self.M))])[None] + dVf[:, None]
        S_daxes = S_par @ S_axes - S_axes @ S_par  # S(omega x axis) = [S(omega), S(axis)]
        dJA = S_daxes @ L + S_axes @ dL
        return A, self._scatter(JA), self._scatter(dJA)

    def _scatter(self, J_chain: np.ndarray) -> np.ndarray:
        """(N, m, 3, M) per chain joint -> (N, nv, 3, M) per velocity index."""
        if self.full_chain:
            return J_chain
        out = np.zeros((self.n_features, self.nv, 3, self.M))
        out[:, self.chain_v] = J_chain
        return out
