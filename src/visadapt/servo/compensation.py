"""The servo loop's latency compensation: the simulator's sense phase, fed by a real clock.

The simulator knows the instant a frame was captured at (its camera model says so); a real
camera gives a capture time. :class:`LatencyCompensation` keeps the times of the latest
ticks, maps a capture time to the latest tick at or before it (the instant ``k_c`` the
frame is moved forward from), measures the camera's frame interval (the image observer
runs only for a camera slower than the loop, as in the simulator) and threads the
observer's state (:class:`~visadapt.runtime.prediction.Observer`, a value) and the latest
step's result (its model) through the shared phase :func:`~visadapt.runtime.phases.sense`.

Proof status: as the simulator's compensation (``docs/robust.md``): exact with exact
estimates, a bounded decaying perturbation otherwise; the observer is outside the proof.
"""

from __future__ import annotations

import math

from ..runtime.phases import sense
from ..runtime.prediction import Prediction

__all__ = ["LatencyCompensation"]


class LatencyCompensation:
    """The loop's compensation (module docstring).

    Args:
        period: the nominal control period [s].
        tau: the observer time constant [s] (0: off), in force once the camera proves
            slower than the loop.
        bias: the observer also learns the model's image-velocity error.
        t0: the start time [s] (the start frame's capture time).

    Attributes:
        predict: the :class:`~visadapt.runtime.prediction.Prediction` (configuration).
        observer: its state after the latest tick; model: the latest step's result.
        k_c: the latest frame's capture instant; gap: its capture time minus the previous
            frame's [s] (None before the second); min_gap: the shortest frame interval [s].
    """

    def __init__(self, period: float, tau: float, bias: bool, t0: float):
        self.period, self.tau = float(period), float(tau)
        self.predict = Prediction(self.period, compensate=True, tau=self.tau, bias=bias)
        self.observer, self.model = self.predict.initial(), None
        self.times = [0.0] * (self.predict.mask + 1)
        self.k_c, self.t_cap, self.min_gap, self.gap = 0, float(t0), math.inf, None

    def tick(self, k: int, t: float) -> None:
        """Tick ``k`` runs at time ``t`` [s] (before its frame, if any)."""
        self.times[k & self.predict.mask] = t

    def frame(self, k: int, t: float, t_cap: float, difference: bool) -> None:
        """A new frame at tick ``k`` (time ``t``) captured at ``t_cap`` [s]: its capture
        instant (the latest tick at or before ``t_cap``, within the history) and interval;
        the observer on while the camera is slower than the loop, the model velocity for a
        difference tracker (``difference``: no velocity given)."""
        j = k
        if t_cap < t:  # captured before this tick: the latest tick at or before the capture
            times, mask, limit = self.times, self.predict.mask, t_cap + 1e-6 * self.period
            while j > 0 and j > k - mask and times[j & mask] > limit:
                j -= 1
        gap = self.gap = t_cap - self.t_cap
        self.k_c, self.t_cap = j, t_cap
        obs = self.observer
        if gap < self.min_gap and self.tau > 0.0:  # the camera's period: the shortest
            self.min_gap = gap  # frame interval (a lost frame only lengthens one)
            slow = gap > self.period * (1.0 + 1e-9)
            obs = obs._replace(tau=self.tau if slow else 0.0)
        if obs.model_velocity != difference:
            obs = obs._replace(model_velocity=difference)
        self.observer = obs

    def sense(self, state, k: int, dq, x, dx, dt: float, missing: bool):
        """``(x, dx, state)`` the law steps on at tick ``k``: the tracker's frame ``x`` [px]
        (velocity ``dx`` [px/s]; joint velocity ``dq`` [rad/s]) moved forward by its age, or
        (``missing``) the last one, ``dt`` [s] after the previous tick; ``state`` with the
        observer's noise estimate (:func:`~visadapt.runtime.phases.sense`)."""
        if missing:
            x, dx, self.observer, state = sense(self.predict, self.observer, self.model, state,
                                                k, dq, dt=dt)
        else:
            x, dx, self.observer, state = sense(self.predict, self.observer, self.model, state,
                                                k, dq, x, dx, self.k_c, dt, self.gap)
        return x, dx, state

    def observe(self, res) -> None:
        """After the controller step: its J*^ and depths are the next tick's model."""
        self.model = res
