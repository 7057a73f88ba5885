"""The output of one controller step (:meth:`visadapt.laws.Controller.step`)."""

from __future__ import annotations

import numpy as np


class StepResult:
    """Output of one controller step (read-only by convention: the step builds a new one
    each time and never looks at it again).

    Attributes:
        command: joint torque tau [N m] (``command_kind == "torque"``) or joint velocity
            command [rad/s] (``"velocity"``), size n.
        rates: time derivative of :attr:`Controller.estimates` (same layout).
        error: image error Delta x = x - x_d (2N,) [px].
        z_hat: estimated depth of each feature point (N,) [m] (an estimate, not a measurement).
        sigma_min: smallest singular value of the estimated Jacobian J*^ [px m/rad].
        s: sliding vector s = dq - dq_r (n,) [rad/s].
        dq_r: joint reference velocity (eq. 22) [rad/s].
        ddq_r: joint reference acceleration (eq. 23) [rad/s^2] (None for the kinematic scheme
            without a servo lead, :mod:`visadapt.laws.kinematic`).
        damped: whether the pseudo-inverse was damped (robust mode's rank-loss measure).
        J_hat: the estimated Jacobian J*^ (2N, n) [px m/rad] (eq. 20) of this step, at its
            configuration, estimates and image point (None: a law that has none); the
            loop's image prediction reads it from here.
    """

    __slots__ = ("command", "rates", "error", "z_hat", "sigma_min", "s", "dq_r", "ddq_r",
                 "damped", "J_hat")

    def __init__(self, command: np.ndarray, rates: np.ndarray, error: np.ndarray,
                 z_hat: np.ndarray, sigma_min: float, s: np.ndarray, dq_r: np.ndarray,
                 ddq_r: np.ndarray | None = None, damped: bool = False,
                 J_hat: np.ndarray | None = None):
        self.command, self.rates, self.error, self.z_hat = command, rates, error, z_hat
        self.sigma_min, self.s, self.dq_r, self.ddq_r, self.damped = sigma_min, s, dq_r, ddq_r, damped
        self.J_hat = J_hat

    def __repr__(self) -> str:
        return (f"StepResult(command={self.command!r}, error={self.error!r}, "
                f"sigma_min={self.sigma_min!r}, damped={self.damped!r})")
