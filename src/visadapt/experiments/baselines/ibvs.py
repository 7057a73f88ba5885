"""Classical image-based visual servoing (IBVS) with a fixed camera.

References: B. Espiau, F. Chaumette, P. Rives, "A new approach to visual servoing in
robotics", IEEE TRA 8(3), 1992; S. Hutchinson, G. D. Hager, P. I. Corke, "A tutorial on
visual servo control", IEEE TRA 12(5), 1996 (the image Jacobian / interaction matrix and the
control ``v = -lambda L^+ e``).

Law (eye-to-hand, joint space, the proportional law with a feed-forward of the target's
image velocity for tracking):

.. math::
    \\dot x = J(q, x)\\,\\dot q,\\qquad J = Z^{-1}(J_z^\\perp(q) - X J_z(q))        (eq. 4)

    \\dot q = \\hat J^{+}(q, x)\\,(\\dot x_d - \\lambda \\Delta x),\\qquad
    \\hat J = \\tilde Z^{-1}(\\hat J_z^\\perp - X \\hat J_z)

with ``J^`` from the *estimated* camera and kinematics (the scenario's initial estimates,
never adapted), the Moore-Penrose pseudo-inverse (least squares when 2N > n) and the depth
``Z~`` either estimated from the same model (``depth="estimated"``: ``z^(q)``) or the true one
(``depth="true"``: an oracle, the usual "known depth" assumption of IBVS).

Assumptions: the estimated Jacobian is close enough to the true one that
``J J^+`` stays positive definite on the error (local convergence only, as Espiau et al.
discuss); the depth used is positive (a negative ``z^`` flips the sign of J^ and drives the
error away); ``J^`` keeps its rank along the motion. No adaptation: a wrong camera leaves a
tracking error of order ``|(J J^+ - I) dx_d| / lambda``.
"""

from __future__ import annotations

import numpy as np

from ...errors import InputError, InvalidGain
from .base import ImageModel, pinv
from .reference import ReferenceLaw, finite_or_zero

DEPTHS = ("estimated", "true")


class IBVS(ReferenceLaw):
    """Classical IBVS, kinematic (joint velocity command).

    Args:
        image: :class:`~visadapt.regressors.image.ImageRegressor`.
        a_z_hat, a_zperp_hat: the (fixed) estimated model (m1,), (m2,).
        alpha: lambda of the law [1/s] (the same alpha as eq. 22 in a comparison).
        depth: "estimated" or "true" (then ``a_z_true`` is the true a_z).
        a_z_true: true a_z (m1,) for ``depth="true"``.
        backend: law-kernel backend.
    """

    name = "ibvs"

    def __init__(self, image, *, a_z_hat, a_zperp_hat, alpha: float, depth: str = "estimated",
                 a_z_true=None, backend: str = "auto"):
        if depth not in DEPTHS:
            raise InputError(f"unknown depth '{depth}'; valid: {', '.join(DEPTHS)}")
        if depth == "true" and a_z_true is None:
            raise InputError("depth='true' needs a_z_true")
        if not (np.isfinite(alpha) and alpha > 0):
            raise InvalidGain("alpha", f"must be a positive number, got {alpha!r}")
        self.model = ImageModel(image, backend)
        self.N, self.n, self.nq = image.N, image.n, image.robot.model.nq
        self.alpha, self.depth_source = float(alpha), depth
        self._w = self.model.weights(a_z_hat, a_zperp_hat)
        self._w_true = (self.model.weights(a_z_true, np.zeros(image.m2)) if depth == "true"
                        else None)
        self._init_estimates(np.zeros(0))

    def reference(self, t, q, dq, x, dx, x_d, dx_d, est):
        """The law's reference (see :meth:`Baseline.reference`): joint reference velocity [rad/s],
        estimate rates, z_hat [m], sigma_min."""
        A, JA, _, _ = self.model.features(q)
        z_hat = self.model.depth(A, self._w)
        z = z_hat if self._w_true is None else self.model.depth(A, self._w_true)
        J = self.model.overall_jacobian(JA, self._w, x, z)
        Jp, sigma = pinv(finite_or_zero(J))
        return Jp @ (dx_d - self.alpha * (x - x_d)), np.zeros(0), z_hat, sigma
