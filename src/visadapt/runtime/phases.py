"""The phases of one control instant, written once for both loops.

The simulator (:mod:`visadapt.sim.loop`) and the deployment loop
(:class:`visadapt.servo.ServoLoop`) run, per control instant, the same functions on the
same values:

* **sense**: :func:`sense`, the image point the law steps on (the camera's frame, moved
  forward by its age with the latency compensation, or predicted without one) and the
  observer's noise estimate handed to the law's state;
* **control**: :meth:`ControllerPort.control <visadapt.runtime.port.ControllerPort.control>`
  (the first instant, checked) / ``step_unchecked``, one pure step of the law on the state
  (its result, J*^ and depths, is the next sense phase's model);
* **guard**: :meth:`Guard.output <visadapt.runtime.guard.Guard.output>` on its output;
* **adapt**: :func:`adapt`, forward Euler of the estimates over the elapsed time (the rates
  zeroed, adaptation paused, while the measurement is missing).

Every phase takes values and returns values: the law's state
(:class:`~visadapt.laws.state.ControllerState`) and the observer's
(:class:`~visadapt.runtime.prediction.Observer`) go in and their successors come out.
The loops keep nothing else between instants but the latest step's result.
"""

from __future__ import annotations

from ..laws.state import ControllerState
from .prediction import Observer, Prediction

__all__ = ["adapt", "sense"]


def sense(predict: Prediction, obs: Observer, model, state: ControllerState, k: int, dq,
          x_frame=None, dx_frame=None, k_c: int | None = None, dt: float | None = None,
          gap: float | None = None):
    """``(x, dx, observer, state)`` at instant ``k`` with the latency compensation: the frame
    ``x_frame`` [px] captured at instant ``k_c`` (None: no frame, lost) moved forward by the
    motion the latest step ``model`` (its J*^ and depths; None before the first) predicts
    from the joint velocity ``dq`` [rad/s] (:meth:`Prediction.at`; ``dt`` [s] since the
    previous instant, ``gap`` [s] the frame interval), the observer's next state, and
    ``state`` with the observer's latest noise estimate [px] (the law's dead zone reads it
    there)."""
    x, dx, obs = predict.at(obs, model, k, dq, x_frame, dx_frame, k_c, dt, gap)
    noise = obs.noise_px
    if noise is not None and noise != state.noise_px:
        state = state.with_image_noise(noise)
    return x, dx, obs, state


def adapt(state: ControllerState, rates, dt: float) -> ControllerState:
    """The estimates integrated over ``dt`` [s] at ``rates`` (forward Euler, the rule of
    both loops); ``rates`` None: adaptation paused, ``state`` unchanged."""
    return state if rates is None else state.advance(rates, dt)
