"""The values a law steps on: its state, the measurement and the reference, each immutable.

:meth:`visadapt.laws.Controller.step` is ``step(state, measurement, reference) ->
StepResult``, a pure function: it reads these three values (and the controller's constant
gains and model) and returns the command and the estimate *rates*. The caller integrates:
``state.advance(result.rates, dt)`` (forward Euler, a real robot's rule) or, in a
continuous-time simulation, ``state.with_estimates(a)`` at each integrator stage. Nothing in
a state is ever written in place; each change is a new state.
"""

from typing import NamedTuple

import numpy as np

from ..errors import as_vector

__all__ = ["ControllerState", "Measurement", "Reference"]


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


class ControllerState(NamedTuple):
    """What a law's step depends on besides its measurement and reference.

    Attributes:
        estimates: all estimates stacked ``[a_d_hat, a_z_hat, a_zperp_hat]`` (read-only
            array; a_d_hat absent for eq. 39).
        t0: start time [s] (robust mode's gain ramp runs on ``t - t0``).
        started: whether the step may run (robust mode with relative thresholds needs
            :meth:`~visadapt.laws.Controller.begin` first; always True in paper mode).
        thresholds: robust mode's (damping, rank-guard) thresholds on sigma_min(J*^)
            [px m/rad], fixed at the start ((0, 0) in paper mode; None before the start).
        rank_loss: sigma_min(J*^) below which damping means rank loss since the start
            [px m/rad] (None: paper mode, least squares, or before the start).
        noise_px: the noise [px per coordinate] of the image points the law steps on, as
            the loop's image observer estimates it (None: not estimated); the kinematic
            adaptation's dead zone widens with it.
        project: the estimates' projection onto the set they are known to lie in, applied
            in place by :meth:`advance` after each Euler step (robust mode's physically
            consistent dynamic estimates, :mod:`visadapt.adaptation.consistency`; None: none).
    """

    estimates: np.ndarray
    t0: float = 0.0
    started: bool = True
    thresholds: tuple[float, float] | None = (0.0, 0.0)
    rank_loss: float | None = None
    noise_px: float | None = None
    project: object = None

    def with_estimates(self, estimates) -> "ControllerState":
        """The same state with other estimates (same size; checked finite, copied).

        Raises:
            ShapeError, NonFiniteInput: wrong size or non-finite values."""
        a = _frozen(as_vector(estimates, "estimates", self.estimates.size).copy())
        return self._replace(estimates=a)

    def advance(self, rates: np.ndarray, dt: float) -> "ControllerState":
        """Forward Euler over ``dt`` [s]: estimates ``a + dt * rates``, then :attr:`project`
        (no check: the loops check the rates with their output guard)."""
        a = self.estimates + dt * rates
        if self.project is not None:
            self.project(a)
        return self._replace(estimates=_frozen(a))

    def with_image_noise(self, sigma_px: float | None) -> "ControllerState":
        """The same state with the image observer's noise estimate [px per coordinate]."""
        return self._replace(noise_px=None if sigma_px is None else float(sigma_px))


class Measurement(NamedTuple):
    """What is measured at one control instant.

    Attributes:
        t: time [s]; q: joint configuration (nq,); dq: joint velocity (nv,) [rad/s];
        x, dx: image points and velocities, stacked (2N,) [px, px/s].
    """

    t: float
    q: np.ndarray
    dq: np.ndarray
    x: np.ndarray
    dx: np.ndarray


class Reference(NamedTuple):
    """The desired image trajectory at one instant: x_d, dx_d, ddx_d (2N,) [px, px/s, px/s^2]."""

    x_d: np.ndarray
    dx_d: np.ndarray
    ddx_d: np.ndarray
