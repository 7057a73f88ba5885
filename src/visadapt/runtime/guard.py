"""The check phase of the closed loop: the bounds a run must stay within.

A run that leaves them stops with status ``"aborted: <reason>"`` (see
:func:`visadapt.sim.simulate`); :class:`Abort` carries the reason from the phase that
found it to the loop. The checks, in the order the loop makes them at each control instant:

1. :meth:`Guard.state`: the state ``(q, dq)`` and the estimates are finite and
   ``max |dq| <= max_joint_speed``;
2. :meth:`Guard.depth`: every feature point is in front of the camera, ``z > min_depth``;
3. :meth:`Guard.output`: the controller's command and rates are finite, the image error
   ``|x - x_d| <= max_error_px`` and, when set (:meth:`Guard.stop_torque`, robust mode's
   ``torque_stop``), every commanded torque within that multiple of its limit. The command
   also reaches robust mode's reference governor here (:mod:`visadapt.sim.governor`).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError

__all__ = ["Abort", "Guard"]


class Abort(Exception):
    """A run left its bounds: the loop stops and returns what it recorded.

    Args:
        reason: the status text after ``"aborted: "`` (the time is appended by the loop).
    """

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class Guard:
    """The run's bounds.

    Args:
        max_joint_speed: abort when ``max |dq|`` exceeds it [rad/s] (> 0).
        max_error_px: abort when ``|x - x_d|`` exceeds it [px] (> 0).
        min_depth: abort when a feature depth is at or below it [m].

    Raises:
        InputError: a non-positive speed or error bound.
    """

    def __init__(self, max_joint_speed: float, max_error_px: float, min_depth: float):
        for nm, bound in (("max_joint_speed", max_joint_speed), ("max_error_px", max_error_px)):
            if not float(bound) > 0:
                raise InputError(f"{nm} must be > 0, got {bound!r}")
        self.max_speed = float(max_joint_speed)
        self.max_speed2 = self.max_speed * self.max_speed
        self.max_error_px = float(max_error_px)
        self.max_err2 = self.max_error_px ** 2
        self.min_depth = float(min_depth)
        self.command_bound = None
        #: |command| / limit of the command the torque stop refused (None: none refused)
        self.refused_over_limit = None
        self.governor = None  # robust mode's reference governor reads each command

    def stop_torque(self, limits: np.ndarray, factor: float) -> None:
        """Abort when a commanded torque exceeds ``factor`` x its limit [N m] (a runaway
        command is stopped before it grows further; the plant clips and flags anything
        between 1x and that). That command is refused: it is recorded but never reaches the
        plant (:attr:`refused_over_limit`). ``factor <= 0`` or no finite limit: off."""
        lim = np.asarray(limits, dtype=float)
        if factor > 0 and np.isfinite(lim).any():
            self.command_bound = factor * lim
            self.command_factor = float(factor)

    def state(self, q: np.ndarray, dq: np.ndarray, estimates: np.ndarray) -> None:
        """Finite state and estimates, joint speed within bound; else :class:`Abort`."""
        # common case in three dot products (ndarray.dot: less call overhead than @): a
        # finite sum means finite entries, and max |v| <= |v|; the exact tests run only when
        # these do not settle it
        vv = dq.dot(dq)
        if not math.isfinite(q.dot(q) + vv + estimates.dot(estimates)) and not (
                np.isfinite(q).all() and np.isfinite(dq).all()
                and np.isfinite(estimates).all()):
            raise Abort("non-finite state")
        if not vv <= self.max_speed2:
            speed = np.abs(dq).max(initial=0.0)
            if speed > self.max_speed:
                raise Abort(f"joint speed {speed:.4g} rad/s above max_joint_speed "
                            f"{self.max_speed:g}")

    def depth(self, z: np.ndarray) -> None:
        """Every depth ``z`` [m] above ``min_depth``; else :class:`Abort`."""
        if min(z.tolist()) <= self.min_depth:
            i = int(np.argmin(z))
            raise Abort(f"feature point {i} at or behind the camera (depth {z[i]:.4g} m)")

    def output(self, command: np.ndarray, rates: np.ndarray, x: np.ndarray,
               x_d: np.ndarray) -> None:
        """Finite controller output, image error ``|x - x_d|`` [px] within bound; else
        :class:`Abort`."""
        if not math.isfinite(command.dot(command) + rates.dot(rates)) and not (
                np.isfinite(command).all() and np.isfinite(rates).all()):
            raise Abort("non-finite controller output")
        if self.governor is not None:
            self.governor.observe(command)
        bound = self.command_bound
        if bound is not None and (np.abs(command) > bound).any():
            i = int(np.argmax(np.abs(command) / bound))
            self.refused_over_limit = float(abs(command[i]) / bound[i] * self.command_factor)
            raise Abort(f"commanded torque {command[i]:.4g} N m at joint {i} above "
                        f"{self.command_factor:g} x its limit {bound[i] / self.command_factor:.4g} N m")
        e = x - x_d
        e2 = e.dot(e)
        if e2 > self.max_err2:
            raise Abort(f"image error {np.sqrt(e2):.4g} px above max_error_px "
                        f"{self.max_err2 ** 0.5:g}")
