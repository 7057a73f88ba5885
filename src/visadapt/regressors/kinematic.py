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
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..parameters import translation_blocks
from ..robot import RobotModel


class KinematicRegressor:
    """Evaluates ``A_k``, ``JA_k`` and ``dJA_k`` for a robot and fixed theta-columns.

    Args:
        robot: the arm and its feature points.
        columns: ``(n_blocks, 3, M)`` theta directions (e.g. ``[theta_0, Theta_1, ...]``).
    """

    def __init__(self, robot: RobotModel, columns: np.ndarray):
        self.robot = robot
        self.model = robot.model
        self.data = self.model.createData()
        blocks = translation_blocks(robot)
        self.n_chain = len(robot.chain)
        self.n_features = robot.n_features
        cols = np.asarray(columns, dtype=float)
        if cols.shape[:2] != (len(blocks), 3):
            raise ValueError(f"columns must be ({len(blocks)}, 3, M), got {cols.shape}")
        self.columns = cols
        self.M = cols.shape[2]
        self.rotation_joints = [b.rotation_joint for b in blocks]
        # velocity index of each chain joint (1-DOF revolute, checked by load_robot)
        self.chain_v = np.array([self.model.joints[j].idx_v for j in robot.chain], dtype=int)
        self.nv = self.model.nv
        self._R = np.empty((len(blocks), 3, 3))
        self._R[0] = np.eye(3)

    def _rotations(self) -> np.ndarray:
        oMi = self.data.oMi
        R = self._R
        for b, j in enumerate(self.rotation_joints):
            R[b] = oMi[j].rotation
        return R

    def compute(self, q: np.ndarray, dq: np.ndarray | None = None):
        """Return ``(A, JA, dJA)`` of shapes (N,3,M), (N,3,n,M), (N,3,n,M) (dJA None w/o dq).

        Runs forward kinematics and joint Jacobians once (``pin.computeJointJacobians``).
        """
        pin.computeJointJacobians(self.model, self.data, q)
        R = self._rotations()
        m, N = self.n_chain, self.n_features
        V = np.einsum("bij,bjm->bim", R, self.columns)  # rotated translations (nb, 3, M)
        Vc, Vf = V[:m], V[m:]
        # L_chain[i] = sum_{j > i} Vc[j]  (translations moved by joint i but placed after it)
        rc = np.cumsum(Vc[::-1], axis=0)[::-1]
        L_chain = np.zeros_like(Vc)
        L_chain[:-1] = rc[1:]
        L = L_chain[None] + Vf[:, None]  # (N, m, 3, M)
        axes = self.data.J[3:6, self.chain_v].T  # (m, 3) world joint axes
        A = rc[0][None] + Vf  # (N, 3, M)
        J_chain = np.cross(axes[None, :, :, None], L, axis=2)  # (N, m, 3, M)
        JA = self._scatter(J_chain)
        if dq is None:
            return A, JA, None
        w = axes * dq[self.chain_v][:, None]  # per-joint angular velocity contributions
        omega_inc = np.cumsum(w, axis=0)  # angular velocity of each chain joint's frame
        omega_parent = np.zeros_like(omega_inc)
        omega_parent[1:] = omega_inc[:-1]
        d_axes = np.cross(omega_parent, axes)
        dVc = np.cross(omega_parent[:, :, None], Vc, axis=1)  # block j rotates with joint j-1
        dVf = np.cross(omega_inc[-1][None, :, None], Vf, axis=1)
        drc = np.cumsum(dVc[::-1], axis=0)[::-1]
        dL_chain = np.zeros_like(dVc)
        dL_chain[:-1] = drc[1:]
        dL = dL_chain[None] + dVf[:, None]
        dJ_chain = np.cross(d_axes[None, :, :, None], L, axis=2) + np.cross(
            axes[None, :, :, None], dL, axis=2
        )
        return A, JA, self._scatter(dJ_chain)

    def _scatter(self, J_chain: np.ndarray) -> np.ndarray:
        """(N, m, 3, M) per chain joint -> (N, 3, nv, M) per velocity index."""
        out = np.zeros((self.n_features, 3, self.nv, self.M))
        out[:, :, self.chain_v, :] = J_chain.transpose(0, 2, 1, 3)
        return out
