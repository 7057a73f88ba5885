"""Velocity-level baselines: a joint reference velocity law, commanded as it is.

A :class:`ReferenceLaw` maps the state, the target and its estimates to a joint reference
velocity dq_r [rad/s] and estimate rates. Commanded directly it is a kinematic controller
for a joint velocity servo (``command_kind = "velocity"``, as eq. 39); through
:class:`visadapt.experiments.baselines.torque_form.TorqueForm` it becomes a torque controller. The
reference must be a pure function of its arguments (the torque form differentiates it).
"""

from __future__ import annotations

from abc import abstractmethod

import numpy as np

from ...laws.step_result import StepResult
from .base import Baseline


class ReferenceLaw(Baseline):
    """Base of the velocity-level baselines; subclasses implement :meth:`reference`."""

    command_kind = "velocity"

    @abstractmethod
    def reference(self, t, q, dq, x, dx, x_d, dx_d, est):
        """``(dq_r (n,) [rad/s], rates (like est), z_hat (N,) [m], sigma_min)`` for the
        estimates ``est`` at time t [s]; pure."""

    def _evaluate(self, t, q, dq, x, dx, x_d, dx_d, ddx_d, est=None) -> StepResult:
        est = self._est if est is None else est
        dq_r, rates, z_hat, sigma = self.reference(t, q, dq, x, dx, x_d, dx_d, est)
        return StepResult(dq_r.copy(), rates, x - x_d, z_hat, sigma, dq - dq_r, dq_r)


def finite_or_zero(v: np.ndarray) -> np.ndarray:
    """v with non-finite entries replaced by zeros (a reference through a zero depth)."""
    return np.where(np.isfinite(v), v, 0.0)
