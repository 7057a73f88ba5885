"""Controller gains, validated once, with the paper's values as a named preset."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InvalidGain, as_gain


@dataclass(frozen=True)
class GainMatrices:
    """The gains of one controller as validated matrices (:meth:`Gains.matrices`).

    Attributes:
        alpha: image error gain [1/s].
        K: sliding-vector gain (n, n) [N m s/rad] (eq. 28; also D of the null-space damping).
        K1: transpose-Jacobian gain (2N, 2N) (eq. 35).
        Gamma_d: dynamic adaptation gain (p, p) ((0, 0) for eq. 39).
        Gamma_z: depth adaptation gain (m1, m1) (eqs. 30 / 37 / 39).
        Gamma_perp: depth-rate-independent adaptation gain (m2, m2) (eqs. 31 / 38 / 39).
    """

    alpha: float
    K: np.ndarray
    K1: np.ndarray
    Gamma_d: np.ndarray
    Gamma_z: np.ndarray
    Gamma_perp: np.ndarray


@dataclass(frozen=True)
class Gains:
    """Gains of the three laws (scalars mean multiples of the identity).

    Attributes:
        alpha: image error gain in dx_r = dx_d - alpha Delta x [1/s] (eq. 22).
        K: sliding-vector gain of eq. 28 [N m s/rad] (inverse-Jacobian-like law).
        K1: transpose-Jacobian gain of eq. 35 [N m s / (px m)^2 ...] (2N x 2N).
        Gamma_d: dynamic adaptation gain (eq. 29/36).
        Gamma_z: depth adaptation gain (eq. 30/37).
        Gamma_perp: depth-rate-independent adaptation gain (eq. 31/38).
    """

    alpha: float = 10.0
    K: object = 40.0
    K1: object = 0.0015
    Gamma_d: object = 200.0
    Gamma_z: object = 0.008
    Gamma_perp: object = 260.0

    @classmethod
    def paper(cls) -> Gains:
        """The paper's simulation gains (Sec. IV): K = 40 I, alpha = 10, Gamma_d = 200 I,
        Gamma_z = 0.008 I, Gamma_perp = 260 I, K1 = 0.0015 I."""
        return cls()

    def matrices(self, n: int, n_image: int, p_d: int, m1: int, m2: int) -> GainMatrices:
        """Validated matrices for an arm with n DOF, 2N = n_image rows, p_d dynamic and
        (m1, m2) kinematic parameters. Adaptation gains may be zero (adaptation off).

        Raises:
            InvalidGain: naming the gain (not finite, wrong size, not symmetric, not
                positive definite; alpha not a positive number).
        """
        try:
            alpha = float(self.alpha)
        except (TypeError, ValueError):
            raise InvalidGain("alpha", f"must be a positive number, got {self.alpha!r}") from None
        if not np.isfinite(alpha) or alpha <= 0:
            raise InvalidGain("alpha", f"must be a positive number, got {self.alpha!r}")
        return GainMatrices(
            alpha=alpha,
            K=as_gain(self.K, "K", n),
            K1=as_gain(self.K1, "K1", n_image),
            # the kinematic scheme (p_d = 0) has no dynamic adaptation
            Gamma_d=(as_gain(self.Gamma_d, "Gamma_d", p_d, allow_zero=True) if p_d
                     else np.zeros((0, 0))),
            Gamma_z=as_gain(self.Gamma_z, "Gamma_z", m1, allow_zero=True),
            Gamma_perp=as_gain(self.Gamma_perp, "Gamma_perp", m2, allow_zero=True),
        )
