"""Feature positions linear in the translations: r_k(q) = W_k(q) theta (architecture §1).

For a fixed set of columns ``Theta = [theta_0, Theta_1, ..., Theta_T]`` (the known part and
one direction per unknown translation entry, see :mod:`visadapt.parameters`), this module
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

from ..parameters import translation_blocks
from ..robot import RobotModel

# skew(a) = (a @ _SKEW).reshape(3, 3): S(a) b = a x b
_SKEW = np.zeros((3, 9))
for _c, (_i, _j, _sgn) in enumerate([(2, 1, 1.0), (0, 2, 1.0), (1, 0, 1.0)]):
    _SKEW[_c, _i * 3 + _j] = _sgn
    _SKEW[_c, _j * 3 + _i] = -_sgn


_SKEW_T = -_SKEW  # (a @ _SKEW_T).reshape(3, 3) = S(a)^T


def skew_stack(v: np.ndarray) -> np.ndarray:
    """Skew matrices S(v_i) (..., 3, 3) of vectors (..., 3): S(a) b = a x b."""
    return (v @ _SKEW).reshape(*v.shape[:-1], 3, 3)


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
        """Constants of :meth:`fused`, checked against :meth:`compute`; False if unsupported."""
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
        nj = model.njoints
        Q0 = 6 * (nj - 1)
        Q = Q0 + 3
        # rows of the constant: L (N, m, M), A (N, M), axes (m); columns: raw^T rows
        nL, nA = N * m * M, N * M
        BigT = np.zeros((nL + nA + m, Q))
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
            f = m + k
            for i in range(m + 1):  # i = m: the position A_k (every chain block)
                blocks = [b for b in range(m) if b > i] if i < m else list(range(m))
                blocks.append(f)
                for b in blocks:
                    r0 = (k * m + i) * M if i < m else nL + k * M
                    BigT[r0:r0 + M, start[b]:start[b] + 3] += coef[b].T
        for i, j in enumerate(chain):  # axis_i = (R_par(j) R0_j) a_j (a_j: local axis)
            S = np.asarray(data0.joints[j].S).reshape(6)
            if np.linalg.norm(S[:3]) > 1e-12 or abs(np.linalg.norm(S[3:]) - 1.0) > 1e-9:
                return False  # not a unit revolute axis
            BigT[nL + nA + i, 6 * (j - 1):6 * (j - 1) + 3] = S[3:]
        tri = np.tril(np.ones((m, m)))  # omega_i = sum_{j <= i} dq_j axis_j
        su = np.vstack([np.triu(np.ones((m, m)), 1), np.ones((1, m))])  # sum_{j > i}; all
        alocal = np.array([np.asarray(data0.joints[j].S).reshape(6)[3:] for j in chain])
        fz = {
            "BigT": BigT, "Q0": Q0, "rawT": np.zeros((Q, 3)), "ee": ee, "nL": nL, "nA": nA,
            "tri": tri, "su": su, "JJ": np.zeros((N, m, 2, M, 3)),
            "lwa": pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,
            # the same constants in structured form (compiled kernels)
            "coef": np.ascontiguousarray(np.array(coef)),  # (nb, 3, M)
            "start": np.array([s if b < m else -1 for b, s in enumerate(start)], dtype=np.int64),
            "alocal": np.ascontiguousarray(alocal),
        }
        self._fz = fz
        # self-check against the reference implementation at a few configurations
        rng = np.random.default_rng(12345)
        for _ in range(3):
            q = robot.random_configuration(rng)
            dq = rng.standard_normal(self.nv)
            A, JA, dJA = self.compute(q, dq)
            A2, JJ, dA = self.fused(q, dq)
            A2 = A2.reshape(N, M, 3).transpose(0, 2, 1)
            JA2 = JJ[:, :, :3 * M].reshape(N, m, M, 3).transpose(0, 1, 3, 2)
            dJA2 = JJ[:, :, 3 * M:].reshape(N, m, M, 3).transpose(0, 1, 3, 2)
            dA_ref = np.einsum("kiam,i->kam", JA, dq)
            scale = max(1.0, float(np.abs(JA).max()), float(np.abs(dJA).max()))
            err = max(float(np.abs(A2 - A).max()), float(np.abs(JA2 - JA).max()),
                      float(np.abs(dJA2 - dJA).max()),
                      float(np.abs(dA.reshape(N, M, 3).transpose(0, 2, 1) - dA_ref).max()))
            if not err <= 1e-10 * scale:
                self._fz = False
                return False
        return fz

    def fused(self, q: np.ndarray, dq: np.ndarray | None = None):
        """The hot-path form of :meth:`compute` (check :meth:`fused_available` first).

        Returns ``(A, JJ, dA)``: ``A`` (N, K) positions, ``JJ`` (N, n, 2K) with ``JA`` in
        ``[..., :K]`` and, when ``dq`` is given, ``dJA`` in ``[..., K:]``; ``dA = JA dq``
        (N, K) (None without dq). Here K = 3M and the flat index is ``column * 3 + xyz``
        (the transpose of :meth:`compute`'s ``xyz * M + column``). ``JJ`` is a buffer
        reused by the next call.
        """
        fz = self._fz
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        rawT = fz["rawT"]
        Q0 = fz["Q0"]
        rawT[:Q0] = pin.computeJointKinematicRegressor(model, data, fz["ee"], fz["lwa"])[:3].T
        rawT[Q0:] = self._oMi[fz["ee"]].rotation.T
        out = fz["BigT"] @ rawT  # (nL + nA + m, 3)
        nL, nA = fz["nL"], fz["nA"]
        N, m, M = self.n_features, self.n_chain, self.M
        L = out[:nL].reshape(N, m, M, 3)
        A = out[nL:nL + nA].reshape(N, 3 * M)
        ST = (out[nL + nA:] @ _SKEW_T).reshape(m, 3, 3)  # S(axis_i)^T
        JJ = fz["JJ"]
        JA4 = JJ[:, :, 0]
        np.matmul(L, ST, out=JA4)  # rows of JA_i^T: (L_i)^T S(axis_i)^T
        JJf = JJ.reshape(N, m, 6 * M)
        if dq is None:
            return A, JJf, None
        JA = JA4.reshape(N, m, 3 * M)
        U = fz["su"] @ (dq[:, None] * JA)  # (N, m + 1, K): sum_{j > i} dq_j JA_j; JA dq
        STw = (fz["tri"] @ (dq[:, None] * ST.reshape(m, 9))).reshape(m, 3, 3)  # S(omega_i)^T
        dJA4 = JJ[:, :, 1]
        np.matmul(JA4, STw, out=dJA4)
        dJA4 += U[:, :m].reshape(N, m, M, 3) @ ST
        return A, JJf, U[:, m]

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
