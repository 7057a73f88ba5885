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


# skew(a) = (a @ _SKEW).reshape(3, 3): S(a) b = a x b
_SKEW = np.zeros((3, 9))
for _c, (_i, _j, _sgn) in enumerate([(2, 1, 1.0), (0, 2, 1.0), (1, 0, 1.0)]):
    _SKEW[_c, _i * 3 + _j] = _sgn
    _SKEW[_c, _j * 3 + _i] = -_sgn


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
