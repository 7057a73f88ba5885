"""Reference governor under torque saturation (robust mode): the reference slows down
instead of winding up.

When the drives saturate, the clipped torque no longer tracks the reference; the image error
and with it ``s``, ``K s`` and the adaptation integrals grow (wind-up), and the reference
keeps running away from the arm. The governor time-scales the desired trajectory:
``x_d^g(t) = x_d(theta(t))`` with the reference time ``theta`` advancing at a rate
``r(t) in [0, 1]``. After each control instant it reads the command and its ratio
``rho = max_i |tau_i| / tau_max,i`` to the effort limits; the target rate is

    r* = 1 for rho <= start,  0 for rho >= 1,  linear in between,

and ``r`` follows it with time constant ``tau_down`` when it must slow (fast) and ``tau_up``
when it may speed up again (slow). Within one control period ``r`` is linear in time, so
the reference handed to the law has exact derivatives:

    dx_d^g = r x_d'(theta),   ddx_d^g = r^2 x_d''(theta) + r' x_d'(theta).

Where Theorem 1's argument holds: the theorem asks for a bounded desired trajectory with
bounded first and second derivatives; ``x_d^g`` is one (``r``, ``r'`` bounded, ``r``
continuous), so the argument holds unchanged whenever the torque is not clipped, and with
``r = 1`` (no command above ``start`` times the limit) it is the published reference. The
clipping itself is outside the proof (the applied torque differs from the law's); the
governor shortens it by lowering the part of the demand the reference causes (inertial and
tracking torque), and the reference resumes where it stopped, so the task is delayed, not
dropped. It cannot help where gravity alone exceeds the limits.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["ReferenceGovernor"]


class ReferenceGovernor:
    """``governor(t) -> (x_d, dx_d, ddx_d)`` of ``trajectory`` in reference time (module
    docstring); :meth:`observe` feeds it each instant's command.

    Args:
        trajectory: ``trajectory(t) -> (x_d, dx_d, ddx_d)``.
        limits: effort limits (nv,) [N m] (non-finite entries are ignored).
        start: command / limit ratio above which the reference slows (0 < start < 1).
        period: the control period [s] (the rate is linear over each).
        tau_down, tau_up: time constants of the rate when slowing / resuming [s].
    """

    def __init__(self, trajectory, limits, period: float, start: float = 0.9,
                 tau_down: float = 0.2, tau_up: float = 1.0, tau_rho: float = 0.05):
        self.trajectory = trajectory
        self.size = getattr(trajectory, "size", None)
        lim = np.asarray(limits, dtype=float)
        self.inv_limits = np.where(np.isfinite(lim) & (lim > 0), 1.0 / np.where(lim > 0, lim, 1.0),
                                   0.0)
        if not 0.0 < start < 1.0:
            raise ValueError(f"governor start must be in (0, 1), got {start!r}")
        self.start, self.tau_down, self.tau_up = float(start), float(tau_down), float(tau_up)
        self.period = float(period)
        self.tau_rho = float(tau_rho)
        self.rho = 0.0  # command / limit ratio, low-passed (tau_rho): noise spikes pass
        self.active = False  # True from the first slowing on (the reference is then late)
        self.t_k = 0.0  # last commit [s]
        self.theta_k = 0.0  # reference time at t_k [s]
        self.r = 1.0  # rate at t_k
        self.dr = 0.0  # rate of the rate over the current period [1/s]
        self.t_query = 0.0
        self.min_rate = 1.0
        self.slowed_steps = 0

    def _at(self, t: float):
        h = t - self.t_k
        return self.theta_k + self.r * h + 0.5 * self.dr * h * h, self.r + self.dr * h

    def __call__(self, t: float):
        self.t_query = t
        if not self.active:
            return self.trajectory(t)  # inactive: the reference itself, bit for bit
        theta, r = self._at(t)
        x, dx, ddx = self.trajectory(theta)
        return x, r * dx, (r * r) * ddx + self.dr * dx

    def observe(self, command: np.ndarray) -> None:
        """Commit the reference time at the last queried instant and set the rate over the
        next period from this instant's command [N m]."""
        t = self.t_query
        theta, r = self._at(t) if self.active else (t, 1.0)
        rho = float(np.max(np.abs(command) * self.inv_limits, initial=0.0))
        self.rho += (rho - self.rho) * (1.0 - math.exp(-self.period / self.tau_rho))
        target = min(1.0, max(0.0, (1.0 - self.rho) / (1.0 - self.start)))
        if target == 1.0 and r == 1.0:
            self.t_k, self.theta_k, self.r, self.dr = t, theta, 1.0, 0.0
            return
        if target < 1.0:
            self.slowed_steps += 1
        self.active = True
        tau = self.tau_down if target < r else self.tau_up
        # first-order lag of the rate over the next period, r linear within it
        new = target + (r - target) * math.exp(-self.period / tau)
        self.t_k, self.theta_k, self.r = t, theta, min(max(r, 0.0), 1.0)
        self.dr = (new - self.r) / self.period
        self.min_rate = min(self.min_rate, self.r)

    def describe(self) -> dict:
        """The governor's record: lowest rate, steps it slowed, the reference's delay [s]."""
        return {"min_rate": self.min_rate, "slowed_steps": self.slowed_steps,
                "reference_delay_s": self.t_k - self.theta_k, "start": self.start}
