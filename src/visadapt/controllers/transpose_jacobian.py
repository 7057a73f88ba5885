"""Adaptive transpose-Jacobian torque control (eqs. 35-38)."""

from __future__ import annotations

import numpy as np

from .base import Controller


class TransposeJacobianController(Controller):
    """Adaptive transpose-Jacobian control (Sec. III-C).

    .. math::
        \\tau = -\\hat J^{*T} K_1 \\hat J^* s + Y_d(q, \\dot q, \\dot q_r, \\ddot q_r) \\hat a_d   (eq. 35)

        \\dot{\\hat a}_d = -\\Gamma_d Y_d^T s                                            (eq. 36)

        \\dot{\\hat a}_z = -\\Gamma_z Y_z^{*T}(q, \\dot q, x + x_d, \\dot x_r) \\Delta x       (eq. 37)

        \\dot{\\hat a}_z^\\perp = \\Gamma_z^\\perp Y_z^{\\perp T}(q, \\dot q) \\Delta x           (eq. 38)

    The paper defines dq_r, s and ddq_r of (35)-(38) by reference to (22)-(24); the same
    definitions are used, with the estimate rates of (37)-(38) inside ddq_r. Note the
    regressors use the measured dq, not dq_r ("non-adaptive" regressors).
    """

    name = "transpose-jacobian"
    command_kind = "torque"
    uses_dynamics = True
    adapts_with_reference = False

    def _feedback(self, s: np.ndarray, ref) -> np.ndarray:
        J = ref.J_hat
        tau = -J.T @ (self.G["K1"] @ (J @ s))
        if self.robust is not None and self.robust.null_space_damping and J.shape[1] > J.shape[0]:
            tau -= self._null_space_damping(J, s)
        return tau

    def _null_space_damping(self, J: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Robust mode: D s with D = K - K J^T (J K J^T)^-1 J K (symmetric, D >= 0, D J^T = 0).

        The transpose feedback acts only in the row space of J*^; for n > 2N the rest of s
        is undamped and, with dynamic estimation errors, drifts. Adding -D s keeps
        V1-dot = -s^T (J^T K1 J + D) s <= 0: the proof of eqs. 35-38 is unchanged. With
        K = omega_k M(q0) (the scaled gains), M^-1 D is omega_k times a projector near q0,
        so a light wrist is not made stiffer than the sampled loop allows (a Euclidean
        projector P K P was: UR10, Kinova and Z1 diverged within milliseconds).
        """
        K = self.G["K"]
        Ks = K @ s
        KJt = K @ J.T
        return Ks - KJt @ np.linalg.solve(J @ KJt, J @ Ks)
