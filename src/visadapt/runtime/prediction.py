"""The image point the controller steps on when the camera's frame is old or missing: the
latency compensation and the image observer of robust mode (``docs/robust.md``), in one place for the
simulator's loop (:mod:`visadapt.sim.loop`) and the user's
:class:`~visadapt.servo.ServoLoop`.

The joint encoders are current; the camera's frame is not. With the controller's estimated
model the image motion since the frame was captured is ``I(k) - I(k_c)``,
``I(k) = I(k-1) + dt_k dx_hat(k-1)``, ``dx_hat_i(k) = (J*^ dq(k))_i / z_hat_i`` (``dt_k`` the
time between instants ``k-1`` and ``k``; J*^ of eq. 20 and the depths z_hat as the latest
controller step returned them (``StepResult.J_hat``, ``z_hat``), at that step's configuration,
estimates and image point: no kinematics is recomputed here).

Two parts, as a law and its state: :class:`Prediction` is the configuration (frozen: the
period, the compensation, the observer), :class:`Observer` the state (a value: the latest
point, frame, bias and noise moments). Each instant the loop hands in the state and the
latest step's result (the model: J*^ and z_hat) and gets the next state back
(:meth:`Prediction.at`); nothing reads the controller, nothing writes into it. The
noise estimate :attr:`Observer.noise_px` is an output the loop hands the law in its state
(:meth:`~visadapt.laws.state.ControllerState.with_image_noise`).

**Re-acquisition** (with the observer, robust mode): while frames are lost the point is
predicted from the model with adaptation paused, and the prediction drifts (the UR5 occlusion
scenario's 3.3 s occlusion: 104 px stacked). The first frame after the gap corrects the
observer's estimate at once (the gap makes its gain nearly 1), which stepped the point the law
saw by that much (a 130 N m torque step in one 1 ms period). Instead the law gets the estimate
plus an offset ``r(t) = (1 - p(t / T)) r0``: ``r0`` the prediction minus the new estimate (the
point the law sees is continuous), removed by the quintic ``p`` (C^2,
:func:`~visadapt.runtime.trajectories.quintic`) over ``T`` = the gap's length (at the rate it
built up), with its rate in ``dx``. That innovation is the gap's accumulated drift, not a
per-frame velocity error or pixel noise: the bias and noise estimates do not learn from it.
Without frames the bias (a model error nothing confirms) fades with its memory
:data:`BIAS_TAU`. Runs without a lost frame are unchanged.

Proof status (``docs/robust.md``): with exact estimates the compensated point and velocity are
x(t) and x-dot, and Theorem 1 holds as published; with estimation errors the substitution is
a bounded perturbation that decays as the estimates converge. The observer replaces x by an
estimate: outside the proof, chosen by measurement. The re-acquisition offset is the same as
tracking the C^2 reference ``x_d(t) - r(t)``, which equals the task's after ``T``: the
argument of robust mode's start blend (V-dot <= 0 along it; the lost frames before it, with
adaptation paused, are outside the proof).
"""

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .trajectories import quintic

__all__ = ["Frame", "Observer", "Prediction", "compensation"]

#: Instants of image motion kept for frames that arrive late (a frame captured earlier than
#: this is moved forward from the oldest kept instant).
HISTORY = 4096

#: Time constant [s] over which the image observer learns the model's image-velocity error
#: (``LoopOptions.observer_bias``). Measured (20 s cells, `visadapt.experiments.envelope.build`):
#: 1 s barely moved the noise-free latency cells, 0.12 s cost the noisy ones (Panda,
#: inverse-Jacobian, 15 Hz / 3 frames / 2 px: 3.18 -> 5.44 px); 0.5 s took the xArm7's
#: transpose law at 30 Hz / 3 frames / 0 px from 1.12 to 0.92 px and cost 3 % there.
BIAS_TAU = 0.5

#: Memory [frames] of the innovation moments from which the observer estimates the pixel noise.
NOISE_FRAMES = 20.0


def compensation(options) -> tuple[bool, float]:
    """(latency compensation, observer time constant [s]) of the loop's
    :class:`~visadapt.runtime.options.LoopOptions`."""
    on = bool(options.predict_image)
    return on, float(options.observer_tau) if on else 0.0


class Frame(NamedTuple):
    """The latest camera frame the observer moves forward.

    Attributes:
        x, dx: the frame's image points [px] and velocity [px/s] as delivered.
        k_given: its capture instant as the loop gave it (None: now).
        base: ``x - I(k_c)`` [px] (None until first needed): the frame moved forward to
            instant k is ``base + I(k)``.
        k_c: the capture instant used (within the history).
    """

    x: np.ndarray
    dx: np.ndarray
    k_given: int | None
    base: np.ndarray | None
    k_c: int


class Observer(NamedTuple):
    """The prediction's state after an instant: a value the loop threads (module docstring).

    Attributes:
        k: the latest instant (-1: none yet).
        x, dx: the point [px] and velocity [px/s] handed to the law at ``k``.
        dx_hat: the model image velocity at ``k`` [px/s] (None: not evaluated).
        frame: the latest :class:`Frame` (None: none yet).
        k_prev: the capture instant of the frame before it.
        bias: the estimate of the model's image-velocity error [px/s] (None: not learnt).
        noise_px: the noise estimate of the point handed to the law [px per coordinate].
        drift: ``period * bias`` [px], the bias's drift over one period (kept: no array
            per instant).
        nu, c0, c1: the latest innovation [px] and the running innovation moments [px^2].
        tau: the observer time constant in force [s] (0: off; the servo loop turns it on
            when the camera proves slower than the loop).
        lost_s: time [s] predicted without a frame since the latest one (0: none lost).
        reacquired: ``(r0, elapsed [s], duration [s])`` of the re-acquisition offset being
            removed (None: none; :meth:`Prediction.at`).
        model_velocity: hand the law ``dx_hat`` for the frames that arrive (a difference
            camera) instead of the camera's own velocity.
        history: the estimated image motion ``I(k)``, one row per instant in a ring of
            ``mask + 1`` rows (row ``k & mask``). Append-only: instant k writes its row once
            and a state reads rows up to its own ``k`` only, so earlier values stay valid
            (a buffer, not copied per instant).
    """

    k: int = -1
    x: np.ndarray | None = None
    dx: np.ndarray | None = None
    dx_hat: np.ndarray | None = None
    frame: Frame | None = None
    k_prev: int = 0
    bias: np.ndarray | None = None
    drift: np.ndarray | None = None
    noise_px: float | None = None
    nu: np.ndarray | None = None
    c0: float = 0.0
    c1: float = 0.0
    tau: float = 0.0
    model_velocity: bool = True
    history: list | None = None
    lost_s: float = 0.0
    reacquired: tuple | None = None


#: an :class:`Observer` from all its fields in order (no defaults: the per-instant build)
_observer = Observer._make


@dataclass(frozen=True)
class Prediction:
    """The measurement the law steps on (module docstring): the configuration; the state is
    an :class:`Observer` each method takes and returns.

    * **lost frame** (every mode): ``x = x_c + I(k) - I(k_c)`` from the last frame that
      arrived (captured at instant ``k_c``), ``dx = dx_hat``; the loop zeroes the estimate
      rates (adaptation pauses).
    * **latency compensation** (``compensate``: the loop's
      :attr:`~visadapt.runtime.options.LoopOptions.predict_image`): the same for every
      frame, also the ones that arrive, so the controller sees the frame moved forward by
      its age (latency plus hold), and the image velocity is ``dx_hat`` (noise-free and
      current, instead of a difference of old noisy frames); with an observer
      (``tau > 0``) a new frame corrects the prediction by ``L = 1 - exp(-gap / tau)`` times
      the difference, and (``bias``) also learns the model's image-velocity error from it;
    * **re-acquisition** (with an observer): the first frame after lost ones; its step is
      handed to the law as an offset removed over the gap's length (module docstring).

    The model is the latest controller step's result (``model``: its ``J_hat`` and
    ``z_hat``; None before the first step); a step without J*^ (``J_hat`` None: a baseline)
    gets the frame held (``dx_hat = 0``).

    Attributes:
        period: control period [s] (the step of :meth:`hold` and the observer's frame
            interval unit).
        n_rows: number of control instants of the run (sizes the history; 0: the default
            :data:`HISTORY`).
        compensate: apply latency compensation to every frame.
        tau: observer time constant [s] at the start (with ``compensate``; 0: off): the
            point is predicted ``x <- x + dt dx_hat`` every instant and a new frame corrects
            it by ``L = 1 - exp(-gap / tau)`` times the difference to the compensated frame,
            gap the time since the previous frame's capture (pixel noise is averaged over
            about ``(2 - L) / L`` frames; the same bandwidth at any camera rate).
        model_velocity: at the start, hand the law ``dx_hat`` instead of the camera's
            velocity for the frames that arrive (a difference camera; a sensor that delivers
            the true velocity keeps it).
        bias: the observer also estimates the error ``b`` of the model image velocity
            (with estimation errors ``dx_hat`` misses part of the true motion, and a
            filtered point lags it by about ``b tau``): the prediction runs at
            ``dx_hat + b`` and each frame adds ``L nu / BIAS_TAU`` to ``b`` [px/s] (``nu``
            the frame minus the prediction, :data:`BIAS_TAU`), a second, slower observer
            state that removes the lag of a steady error (``LoopOptions.observer_bias``).
    """

    period: float
    n_rows: int = 0
    compensate: bool = False
    tau: float = 0.0
    model_velocity: bool = True
    bias: bool = False

    #: the history's size minus one (instant k is row ``k & mask``; a power of two less one)
    mask: int = field(init=False, repr=False)

    def __post_init__(self):
        need = int(self.n_rows) + 2 if self.n_rows else HISTORY
        object.__setattr__(self, "mask", (1 << (need - 1).bit_length()) - 1)

    def initial(self) -> Observer:
        """The state before the first instant: no frame, no model, the configured observer."""
        return Observer(tau=float(self.tau), model_velocity=bool(self.model_velocity))

    @staticmethod
    def measured(obs: Observer, x: np.ndarray, dx: np.ndarray) -> Observer:
        """A frame arrived (no compensation): predictions of lost frames start from it."""
        return obs._replace(x=x, dx=dx)

    def hold(self, obs: Observer, model, dq: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, Observer]:
        """``(x, dx, state)`` for an instant without a frame (no latency compensation):
        ``x`` advanced one period at the last velocity, ``dx = dx_hat`` of ``model``."""
        x = obs.x + self.period * obs.dx
        dx = _velocity(model, dq)
        if dx is None:
            dx = np.zeros_like(x)
        return x, dx, obs._replace(x=x, dx=dx)

    def at(self, obs: Observer, model, k: int, dq: np.ndarray, x_frame=None, dx_frame=None,
           k_c: int | None = None, dt: float | None = None, gap: float | None = None
           ) -> tuple[np.ndarray, np.ndarray, Observer]:
        """``(x, dx, state)`` for instant k after the step ``model`` (the latest
        :class:`~visadapt.laws.step_result.StepResult`, None before the first; ``dq``
        [rad/s]; ``k`` counts up by one from the first call;
        ``dt`` [s] since the previous instant, default the period; the first call needs a
        frame): the frame ``x_frame`` captured at ``k_c`` moved forward by the estimated
        motion since (latency compensation), or, without a frame (``x_frame`` None: lost),
        the last frame that arrived moved forward the same way. Between frames the loops hand
        the latest frame again with its ``k_c`` (not new); None means the camera lost it
        (the instants counted in ``lost_s``, the next frame a re-acquisition). ``gap``: a
        new frame's capture time minus the previous one's [s] (the observer's frame
        interval; default from the capture instants, in periods)."""
        dt = self.period if dt is None else dt
        mask = self.mask
        frame = obs.frame
        new = x_frame is not None and (frame is None or k_c != frame.k_given)
        if new:
            kc = k if (k_c is None or k_c > k) else max(k_c, k - mask)
            frame = Frame(x_frame, dx_frame, k_c, None, kc)
        history, inc = self._motion(obs, k, dt, frame.x.size)
        if frame.base is None and frame.k_c != k:  # x_c - I(k_c), once: then one addition
            frame = frame._replace(base=frame.x - history[frame.k_c & mask])
        observing = obs.tau > 0.0 and obs.x is not None
        moved = None  # the frame moved forward by its age (the observer's prediction stands
        if new or not observing:  # for it between frames)
            moved = frame.x if frame.k_c == k else frame.base + history[k & mask]
        bias, drift, noise = obs.bias, obs.drift, (obs.noise_px, obs.nu, obs.c0, obs.c1)
        lost_s, reacq = obs.lost_s, obs.reacquired
        if observing:  # observer: predict, blend a new frame in
            pred = obs.x + (dt * obs.dx if inc is None else inc)
            if bias is not None:
                pred += drift if dt == self.period else dt * bias
            if x_frame is None:  # lost: the bias, unconfirmed, fades with its own memory
                lost_s += dt
                if bias is not None:
                    bias = bias * math.exp(-dt / BIAS_TAU)
                    drift = self.period * bias
            x = pred
            if new and lost_s > 0.0:  # re-acquired: the frame taken, its step removed smoothly
                x = self._blend(obs, pred, moved, frame.k_c, gap)[0]
                reacq, lost_s = _reacquire(reacq, pred - x, lost_s), 0.0
            else:
                if new:
                    x, bias, noise = self._blend(obs, pred, moved, frame.k_c, gap)
                    drift = None if bias is None else self.period * bias
                if reacq is not None:
                    reacq = (reacq[0], reacq[1] + dt, reacq[2]) if reacq[1] + dt < reacq[2] else None
        else:
            x = moved
        dx_hat = _velocity(model, dq)
        dx = np.zeros_like(x) if dx_hat is None else dx_hat
        out = _observer((k, x, dx, dx_hat, frame, frame.k_c if new else obs.k_prev, bias, drift,
                         *noise, obs.tau, obs.model_velocity, history, lost_s, reacq))
        if model is None or (not obs.model_velocity and x_frame is not None):
            return x, frame.dx, out  # the camera's own velocity (first step, true velocity)
        if reacq is not None:  # the law's point: the estimate plus the offset left
            r0, t_r, T = reacq
            p, dp, _ = quintic(t_r / T)
            return x + (1.0 - p) * r0, dx - (dp / T) * r0, out
        return x, dx, out

    def _motion(self, obs: Observer, k: int, dt: float, size: int):
        """``(history, dt dx_hat(k-1) or None)``: ``I(k) = I(k-1) + dt dx_hat(k-1)`` written
        into row k (once per instant)."""
        history, mask, prev = obs.history, self.mask, obs.k
        if history is None or history[0].size != size:
            history = [np.zeros(size) for _ in range(mask + 1)]
        inc = None
        if k != prev:
            Ik = history[k & mask]
            if prev < 0:
                Ik[:] = 0.0
            elif obs.dx_hat is None:
                Ik[:] = history[prev & mask]
            else:
                inc = dt * obs.dx_hat
                np.add(history[prev & mask], inc, out=Ik)
        return history, inc

    def _blend(self, obs: Observer, pred, moved, kc: int, gap):
        """``(x, bias, noise moments)``: a new frame (``moved``: it, moved forward by its
        age) blended into the prediction ``pred`` with ``L = 1 - exp(-gap / tau)``; the bias
        and noise estimates learn from the innovation ``nu = moved - pred``."""
        gap = (self.period * max(kc - obs.k_prev, 1) if gap is None  # the frame interval
               else max(gap, self.period))  # (longer after lost frames: trusted more)
        gain = 1.0 - math.exp(-gap / obs.tau)
        nu = moved - pred
        bias = obs.bias
        if self.bias:  # the model's error, learnt over BIAS_TAU
            step = (gain / BIAS_TAU) * nu
            bias = step if bias is None else bias + step
        return pred + gain * nu, bias, _noise(obs, nu, gain)


def _reacquire(reacq, step: np.ndarray, lost_s: float) -> tuple:
    """The re-acquisition offset ``(r0, 0, T)`` after a frame ends ``lost_s`` [s] without
    frames: ``r0`` the point the law saw (the prediction) minus the observer's new estimate
    [px], plus what is left of an offset still being removed; ``T`` [s] the gap's length (the
    offset is removed at the rate it built up), at least that offset's remaining time."""
    if reacq is None:
        return step, 0.0, lost_s
    r0, t_r, T = reacq
    return step + (1.0 - quintic(t_r / T)[0]) * r0, 0.0, max(lost_s, T - t_r)


def _noise(obs: Observer, nu: np.ndarray, gain: float) -> tuple:
    """The noise estimate from the innovations ``nu`` [px] of the frames blended with gain
    ``L``: with running means (:data:`NOISE_FRAMES`) ``c0`` of ``nu_k . nu_k`` and ``c1`` of
    ``nu_k . nu_(k-1)``, a steady filter has ``c0 = P + r`` and ``c1 = (1 - L) P - L r`` (P
    the prediction's error variance, r the frame noise's, summed over the 2N coordinates),
    so ``r = (1 - L) c0 - c1``; the point it hands the law keeps ``L / (2 - L)`` of it
    (:attr:`Observer.noise_px`, read by the loop). Returns ``(noise_px, nu, c0, c1)``."""
    b = 1.0 / NOISE_FRAMES
    c0 = obs.c0 + b * (float(nu.dot(nu)) - obs.c0)
    c1 = obs.c1 if obs.nu is None else obs.c1 + b * (float(nu.dot(obs.nu)) - obs.c1)
    r = max((1.0 - gain) * c0 - c1, 0.0) / nu.size
    return math.sqrt(r * gain / (2.0 - gain)), nu, c0, c1


def _velocity(model, dq) -> np.ndarray | None:
    """``dx_hat = (J*^ dq)_i / z_hat_i`` [px/s] of the latest step's J*^ and depths (None
    when it cannot be evaluated: no step yet, no J*^, a depth <= 0). Finite: dq is checked by
    the loop, and J*^ by the output guard (the command is computed from it)."""
    if model is None:
        return None
    J, z = model.J_hat, model.z_hat
    if J is None:
        return None
    depths = z.tolist()
    if not min(depths) > 0.0:
        return None
    dx = J.dot(dq)
    dx /= depths[0] if len(depths) == 1 else z.repeat(2)  # (one point: the same quotients)
    return dx
