"""The image point the controller steps on when the camera's frame is old or missing: the
latency compensation and the image observer of robust mode (``docs/robust.md``), in one place for the
simulator's loop (:mod:`visadapt.sim.loop`) and the user's
:class:`~visadapt.servo.ServoLoop`.

The joint encoders are current; the camera's frame is not. With the controller's estimated
model the image motion since the frame was captured is ``I(k) - I(k_c)``,
``I(k) = I(k-1) + dt_k dx_hat(k-1)``, ``dx_hat_i(k) = (J*^ dq(k))_i / z_hat_i`` (``dt_k`` the
time between instants ``k-1`` and ``k``; J*^ of eq. 20 and the depths z_hat as the latest
controller step returned them (``StepResult.J_hat``, ``z_hat``), at that step's configuration,
estimates and image point: no kinematics is recomputed here). The observer reads nothing of
the controller and writes nothing into it: its noise estimate :attr:`Prediction.noise_px` is
an output the loop hands the law in its state
(:meth:`~visadapt.laws.state.ControllerState.with_image_noise`).

Proof status (``docs/robust.md``): with exact estimates the compensated point and velocity are
x(t) and x-dot, and Theorem 1 holds as published; with estimation errors the substitution is
a bounded perturbation that decays as the estimates converge. The observer replaces x by an
estimate: outside the proof, chosen by measurement.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["Prediction", "compensation"]

#: Instants of image motion kept for frames that arrive late (a frame captured earlier than
#: this is moved forward from the oldest kept instant).
HISTORY = 4096

#: Time constant [s] over which the image observer learns the model's image-velocity error
#: (``Robustness.observer_bias``). Measured (20 s cells, `visadapt.experiments.envelope.build`): 1 s
#: barely moved the noise-free latency cells, 0.12 s cost the noisy ones (Panda,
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


class Prediction:
    """The measurement the law steps on (module docstring).

    * **lost frame** (every mode): ``x = x_c + I(k) - I(k_c)`` from the last frame that
      arrived (captured at instant ``k_c``), ``dx = dx_hat``; the loop zeroes the estimate
      rates (adaptation pauses).
    * **latency compensation** (``compensate``: robust mode's
      :attr:`~visadapt.laws.robust.Robustness.predict_image`): the same for every
      frame, also the ones that arrive, so the controller sees the frame moved forward by
      its age (latency plus hold), and the image velocity is ``dx_hat`` (noise-free and
      current, instead of a difference of old noisy frames); with an observer
      (``tau > 0``) a new frame corrects the prediction by ``L = 1 - exp(-gap / tau)`` times
      the difference, and (``bias``) also learns the model's image-velocity error from it.

    A step without J*^ (``StepResult.J_hat`` None: a baseline) gets the frame held
    (``dx_hat = 0``).

    Args:
        period: control period [s] (the step of :meth:`__call__` and the observer's frame
            interval unit).
        n_rows: number of control instants of the run (sizes the history; 0: the default
            :data:`HISTORY`).
        compensate: apply latency compensation to every frame.
        tau: observer time constant [s] (with ``compensate``; 0: off): the point is
            predicted ``x <- x + dt dx_hat`` every instant and a new frame corrects it by
            ``L = 1 - exp(-gap / tau)`` times the difference to the compensated frame, gap
            the time since the previous frame's capture (pixel noise is averaged over about
            ``(2 - L) / L`` frames; the same bandwidth at any camera rate).
        model_velocity: hand the law ``dx_hat`` instead of the camera's velocity for the
            frames that arrive (a difference camera; a sensor that delivers the true
            velocity keeps it).
        bias: the observer also estimates the error ``b`` of the model image velocity
            (with estimation errors ``dx_hat`` misses part of the true motion, and a
            filtered point lags it by about ``b tau``): the prediction runs at
            ``dx_hat + b`` and each frame adds ``L nu / BIAS_TAU`` to ``b`` [px/s] (``nu``
            the frame minus the prediction, :data:`BIAS_TAU`), a second, slower observer
            state that removes the lag of a steady error (``LoopOptions.observer_bias``).
    """

    def __init__(self, period: float, n_rows: int = 0, compensate: bool = False,
                 tau: float = 0.0, model_velocity: bool = True, bias: bool = False):
        self.bias_on = bool(bias)
        self.model_velocity = bool(model_velocity)
        self.tau = float(tau)
        self.period = float(period)
        self.compensate = bool(compensate)
        need = int(n_rows) + 2 if n_rows else HISTORY  # a power of two at least that
        #: the history's size minus one (instant k is row ``k & mask``)
        self.mask = (1 << (need - 1).bit_length()) - 1
        self._I = None
        self.reset()

    def reset(self) -> None:
        """Forget the frames, the image motion and the latest step."""
        self._kc_prev = 0
        self._k = -1  # latest instant of at()
        self.x = None
        self.dx = None
        self.dx_hat = None  # dx_hat of the latest instant (None: not evaluated)
        self.frame = None  # [x, dx, k_c as given, x - I(k_c) or None, k_c used]: latest frame
        self.z_hat = None
        self._z2 = None
        self._J = None  # J*^ of the latest step
        self.steps = 0
        self.bias = None  # the observer's estimate of the model's image-velocity error [px/s]
        self.noise_px = None  # its estimate of the noise of its point [px per coordinate]
        self._nu, self._c0, self._c1 = None, 0.0, 0.0

    def _noise(self, nu: np.ndarray, gain: float) -> None:
        """Estimate the noise from the innovations ``nu`` [px] of the frames blended with gain
        ``L``: with running means (:data:`NOISE_FRAMES`) ``c0`` of ``nu_k . nu_k`` and ``c1``
        of ``nu_k . nu_(k-1)``, a steady filter has ``c0 = P + r`` and ``c1 = (1 - L) P - L r``
        (P the prediction's error variance, r the frame noise's, summed over the 2N
        coordinates), so ``r = (1 - L) c0 - c1``; the point it hands the law keeps
        ``L / (2 - L)`` of it (:attr:`noise_px`, read by the loop)."""
        b = 1.0 / NOISE_FRAMES
        self._c0 += b * (float(nu.dot(nu)) - self._c0)
        if self._nu is not None:
            self._c1 += b * (float(nu.dot(self._nu)) - self._c1)
        self._nu = nu
        r = max((1.0 - gain) * self._c0 - self._c1, 0.0) / nu.size
        self.noise_px = math.sqrt(r * gain / (2.0 - gain))

    def measured(self, x: np.ndarray, dx: np.ndarray, k_c: int | None = None) -> None:
        """A frame arrived (no compensation): predictions of lost frames start from it."""
        self.x, self.dx = x, dx

    def step_result(self, res) -> None:
        """After each controller step: keep its J*^ and depths (the prediction's model)."""
        self._J = res.J_hat
        z = res.z_hat
        self._z2 = z.repeat(2)
        self.z_hat = z
        self._z_ok = min(z.tolist()) > 0.0

    def _velocity(self, dq) -> np.ndarray | None:
        """``dx_hat = (J*^ dq)_i / z_hat_i`` [px/s] of the latest step's J*^ and depths (None
        when it cannot be evaluated: no step yet, a depth <= 0). Finite: dq is checked by
        the loop, and J*^ by the output guard (the command is computed from it)."""
        if self.z_hat is None or self._J is None or not self._z_ok:
            return None
        dx = self._J.dot(dq)
        dx /= self._z2
        return dx

    def at(self, k: int, q: np.ndarray, dq: np.ndarray, x_d: np.ndarray, x_frame=None,
           dx_frame=None, k_c: int | None = None, dt: float | None = None,
           gap: float | None = None):
        """``(x, dx)`` for instant k (``k`` counts up by one from the first call; ``dt`` [s]
        since the previous instant, default the period): the frame ``x_frame`` captured at
        ``k_c`` moved forward by the estimated motion since (latency compensation), or,
        without a frame (lost), the last frame that arrived moved forward the same way.
        ``gap``: a new frame's capture time minus the previous one's [s] (the observer's
        frame interval; default from the capture instants, in periods)."""
        if dt is None:
            dt = self.period
        self.steps += x_frame is None
        # I(k) = I(k-1) + dt dx_hat(k-1): the estimated image motion, one array per instant
        I, mask, prev = self._I, self.mask, self._k
        if I is None or I[0].size != x_d.size:
            I = self._I = [np.zeros(x_d.size) for _ in range(mask + 1)]
        Ik = I[k & mask]
        inc = None  # dt dx_hat(k-1) [px]
        if k != prev:
            if prev < 0:
                Ik[:] = 0.0
            elif self.dx_hat is None:
                Ik[:] = I[prev & mask]
            else:
                inc = dt * self.dx_hat
                np.add(I[prev & mask], inc, out=Ik)
            self._k = k
        frame = self.frame
        new = x_frame is not None and (frame is None or k_c != frame[2])
        if new:
            kc = k if (k_c is None or k_c > k) else max(k_c, k - mask)
            frame = self.frame = [x_frame, dx_frame, k_c, None, kc]
        xf, dxf, _, base, kc = frame
        if base is None and kc != k:  # x_c - I(k_c), once: then one addition per instant
            base = frame[3] = xf - I[kc & mask]
        if self.tau > 0.0 and self.x is not None:  # observer: predict, blend a new frame in
            pred = self.x + (dt * self.dx if inc is None else inc)
            if self.bias is not None:  # (one period's drift kept: no array per instant)
                pred += self._bias_T if dt == self.period else dt * self.bias
            if new:
                x = xf if kc == k else base + Ik  # the frame moved forward by its age
                gap = (self.period * max(kc - self._kc_prev, 1) if gap is None  # frame
                       else max(gap, self.period))  # interval (longer after lost frames:
                gain = 1.0 - math.exp(-gap / self.tau)  # the new frame is trusted more)
                nu = x - pred
                x = pred + gain * nu
                if self.bias_on:  # the model's error, learnt over BIAS_TAU
                    step = (gain / BIAS_TAU) * nu
                    self.bias = step if self.bias is None else self.bias + step
                    self._bias_T = self.period * self.bias
                self._noise(nu, gain)
            else:
                x = pred
        else:
            x = xf if kc == k else base + Ik  # the frame moved forward by its age
        if new:
            self._kc_prev = kc
        dx = self.dx_hat = self._velocity(dq)
        if dx is None:
            dx = np.zeros_like(x)
        self.x, self.dx = x, dx
        if self.z_hat is None or (not self.model_velocity and x_frame is not None):
            return x, dxf  # the camera's own velocity (first step, or a true-velocity sensor)
        return x, dx

    def __call__(self, q: np.ndarray, dq: np.ndarray, x_d: np.ndarray):
        """``(x, dx)`` predicted for an instant without a frame (no latency compensation):
        ``x`` advanced one period at the last velocity, ``dx = dx_hat``."""
        self.steps += 1
        x = self.x + self.period * self.dx
        dx = self._velocity(dq)
        if dx is None:
            dx = np.zeros_like(x)
        self.x, self.dx = x, dx
        return x, dx
