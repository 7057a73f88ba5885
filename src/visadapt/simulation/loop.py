"""The closed loop's time loop: at each control instant the phases, in this order,

* **measure**: the plant's joint state, the camera's true image measurement and the target,
  then what the (possibly imperfect) camera delivers;
* **check**: the bounds (:class:`~visadapt.simulation.guard.Guard`) after each phase whose
  output they bound;
* **control**: one controller step (:class:`~visadapt.simulation.port.ControllerPort`);
* **hold**: the plant holds the command (saturated) until the next instant;
* **integrate**: the estimates (forward Euler, sampled mode) and the plant over the period;
* **record**: each phase's output goes to the :class:`~visadapt.simulation.recorder.Recorder`
  as soon as it exists, so an aborted instant keeps what it produced before the abort.

**A missing measurement** (the camera lost the frame: ``x`` and ``dx`` NaN, see
:class:`~visadapt.simulation.sensors.CameraSensor`) is a normal input, never an error:
:class:`Prediction` stands in for the camera from the estimated model (``x`` integrated with
``dx_i = (J*^ dq)_i / z_hat_i``, the law's own J*^ and depths), the controller steps on the
prediction, and the estimate rates are zeroed (adaptation pauses: no gradient step on an
error nobody measured). Each such instant is counted (``measurement_missing_steps``).

In ``"continuous"`` mode the measure, check and control phases run inside every RK4 stage
(:class:`_ClosedLoop`), which integrates ``[q, dq, estimates]`` with the plant's model.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np

from .guard import Abort, Guard
from .integrators import rk4_step
from .plant import Plant, SimulatedPlant
from .port import ControllerPort
from .recorder import Recorder
from .sensors import CameraSensor, FeatureMeasurement
from .target import Target

__all__ = ["Loop", "Prediction", "Progress", "run_loop"]


class Prediction:
    """The image point the controller steps on when the camera's frame is old or missing.

    The joint encoders are current; the camera's frame is not. With the controller's
    estimated model the image motion since the frame was captured is
    ``I(k) - I(k_c)``, ``I(k+1) = I(k) + T dx_hat(k)``, ``dx_hat_i = (J*^(q) dq)_i / z_hat_i``
    (J*^ of eq. 20 at the current estimates, the depths of the latest step).

    * **lost frame** (every mode): ``x = x_c + I(k) - I(k_c)`` from the last frame that
      arrived (captured at instant ``k_c``), ``dx = dx_hat``; the loop zeroes the estimate
      rates (adaptation pauses).
    * **latency compensation** (``compensate``: robust mode's
      :attr:`~visadapt.controllers.robust.Robustness.predict_image`): the same for every
      frame, also the ones that arrive, so the controller sees the frame moved forward by
      its age (latency plus hold), and the image velocity is ``dx_hat`` (noise-free and
      current, instead of a difference of old noisy frames); with an observer
      (``tau > 0``) a new frame corrects the prediction by ``L = 1 - exp(-gap / tau)`` times
      the difference.

    A controller without ``image_jacobian`` gets the frame held (``dx_hat = 0``).

    Args:
        controller: the controller (``image_jacobian(q, x, x_d)`` used when offered).
        period: control period [s].
        n_rows: number of control instants of the run.
        compensate: apply latency compensation to every frame.
        tau: observer time constant [s] (with ``compensate``; 0: off): the point is
            predicted ``x <- x + T dx_hat`` every instant and a new frame corrects it by
            ``L = 1 - exp(-gap / tau)`` times the difference to the compensated frame, gap
            the time since the previous frame's capture (pixel noise is averaged over about
            ``(2 - L) / L`` frames; the same bandwidth at any camera rate).
        model_velocity: hand the law ``dx_hat`` instead of the camera's velocity for the
            frames that arrive (a difference camera; a sensor that delivers the true
            velocity keeps it).
    """

    def __init__(self, controller, period: float, n_rows: int = 0, compensate: bool = False,
                 tau: float = 0.0, model_velocity: bool = True):
        self.jacobian = getattr(controller, "image_jacobian", None)
        self.model_velocity = bool(model_velocity)
        self.tau = float(tau)
        self._kc_prev = 0
        self.period = float(period)
        self.compensate = bool(compensate)
        self.n_rows = int(n_rows)
        self._I = None
        self.x = None
        self.dx = None
        self.frame = None  # (x, dx, k_c) of the latest frame that arrived
        self.z_hat = None
        self.steps = 0

    def measured(self, x: np.ndarray, dx: np.ndarray, k_c: int | None = None) -> None:
        """A frame arrived (captured at instant ``k_c``): predictions start from it."""
        self.x, self.dx = x, dx
        self.frame = (x, dx, k_c)

    def step_result(self, res) -> None:
        """Keep the depths of the latest step (the prediction's scale)."""
        self.z_hat = np.asarray(res.z_hat, dtype=float)

    def _velocity(self, q, dq, x, x_d) -> np.ndarray:
        """``dx_hat = (J*^ dq)_i / z_hat_i`` [px/s] (zero when it cannot be evaluated)."""
        dx = np.zeros_like(x)
        if self.jacobian is None or self.z_hat is None or not np.all(self.z_hat > 0):
            return dx
        try:
            J = np.asarray(self.jacobian(q, x, x_d), dtype=float)
            dx = (J @ dq) / np.repeat(self.z_hat, 2)
        except Exception:  # noqa: BLE001 -- a failed prediction holds the point
            return np.zeros_like(x)
        return dx if np.isfinite(dx).all() else np.zeros_like(x)

    def at(self, k: int, q: np.ndarray, dq: np.ndarray, x_d: np.ndarray, x_frame=None,
           dx_frame=None, k_c: int | None = None):
        """``(x, dx)`` for instant k: the frame ``x_frame`` captured at ``k_c`` moved forward
        by the estimated motion since (latency compensation), or, without a frame (lost),
        the last frame that arrived moved forward the same way."""
        self.steps += x_frame is None
        if self._I is None:
            self._I = np.zeros((self.n_rows + 2, (x_d.size)))
        new = x_frame is not None and (self.frame is None or k_c != self.frame[2])
        if x_frame is not None:
            self.frame = (x_frame, dx_frame, k_c)
        xf, dxf, kc = self.frame
        if kc is None or kc > k:  # no capture instant known: hold the frame
            kc = k
        x = xf + (self._I[k] - self._I[kc])  # the frame moved forward by its age
        if self.tau > 0.0 and self.x is not None:  # observer: blend a new frame in
            pred = self.x + self.period * self.dx
            if new:
                gap = self.period * max(kc - self._kc_prev, 1)  # frame interval (longer
                gain = 1.0 - np.exp(-gap / self.tau)  # after lost frames: trusted more)
                x = pred + gain * (x - pred)
            else:
                x = pred
        if new:
            self._kc_prev = kc
        ref = self.x if self.x is not None else x
        dx = self._velocity(q, dq, ref, x_d)
        if k + 1 < self._I.shape[0]:
            self._I[k + 1] = self._I[k] + self.period * dx
        self.x, self.dx = x, dx
        if self.z_hat is None or (not self.model_velocity and x_frame is not None):
            return x, dxf  # the camera's own velocity (first step, or a true-velocity sensor)
        return x, dx

    def __call__(self, q: np.ndarray, dq: np.ndarray, x_d: np.ndarray):
        """``(x, dx)`` predicted for an instant without a frame (no latency compensation):
        ``x`` advanced one period at the last velocity, ``dx = dx_hat``."""
        self.steps += 1
        x = self.x + self.period * self.dx
        dx = self._velocity(q, dq, x, x_d)
        self.x, self.dx = x, dx
        return x, dx


class Progress:
    """A minimal progress bar on stderr, refreshed at most every 0.25 s.

    Args:
        total: the simulated duration [s].
    """

    def __init__(self, total: float, width: int = 30):
        self.total = total
        self.width = width
        self.start = time.perf_counter()
        self.last = -1.0

    def update(self, t: float, force: bool = False) -> None:
        """Show simulated time ``t`` [s]."""
        now = time.perf_counter()
        if not force and now - self.last < 0.25:
            return
        self.last = now
        frac = min(max(t / self.total, 0.0), 1.0)
        fill = int(round(frac * self.width))
        bar = "#" * fill + "." * (self.width - fill)
        sys.stderr.write(f"\rsimulate [{bar}] {100 * frac:5.1f}%  t = {t:.2f}/{self.total:.2f} s"
                         f"  ({now - self.start:.1f} s)")
        sys.stderr.flush()

    def close(self, t: float) -> None:
        """Show ``t`` [s] and end the line."""
        self.update(t, force=True)
        sys.stderr.write("\n")
        sys.stderr.flush()


@dataclass
class Loop:
    """The parts of one run and the loop's clock.

    Attributes:
        period: control period [s] (sampled) / recording period (continuous).
        integrator_step: RK4 step of the continuous closed loop [s].
        substeps: RK4 steps per period (continuous mode).
        n_periods: number of control periods K (instants ``0 .. K``).
        t: start of the current control period [s].
        t_eval: latest controller evaluation inside an RK4 stage (continuous mode) [s].
    """

    plant: Plant
    port: ControllerPort
    guard: Guard
    record: Recorder
    measure: FeatureMeasurement
    sensor: CameraSensor
    target: Target
    period: float
    integrator_step: float
    substeps: int
    n_periods: int
    progress: Progress | None = None
    prediction: Prediction | None = None
    t: float = 0.0
    t_eval: float = 0.0


def run_loop(loop: Loop, mode: str, estimates: np.ndarray) -> str:
    """Run ``loop`` from the plant's current state and the initial ``estimates``.

    Returns:
        the status: ``"ok"``, or ``"aborted: <reason> at t = <t> s"`` (the controller then
        keeps the last recorded estimates).
    """
    with np.errstate(all="ignore"):
        try:
            (_sampled if mode == "sampled" else _continuous)(loop, estimates.copy())
        except Abort as ab:
            rec = loop.record
            last = rec.last
            if last >= 0 and np.isfinite(rec.estimates[last]).all():
                loop.port.set_estimates(rec.estimates[last].copy())
            return f"aborted: {ab.reason} at t = {max(loop.t, loop.t_eval):.4f} s"
    return "ok"


def _sampled(lp: Loop, est: np.ndarray) -> None:
    """The digital controller: one step per instant, zero-order hold, forward-Euler estimates."""
    plant, port, guard, rec = lp.plant, lp.port, lp.guard, lp.record
    measure, sensor, target = lp.measure, lp.sensor, lp.target
    Tc, last, bar = lp.period, lp.n_periods, lp.progress
    # the phases as local names (this loop runs every few ms of simulated time)
    control, set_estimates, hold, advance = port.control, port.set_estimates, plant.hold, \
        plant.advance
    check_state, check_depth, check_output = guard.state, guard.depth, guard.output
    rec_state, rec_measurement, rec_delivered, rec_output, rec_applied = (
        rec.state, rec.measurement, rec.delivered, rec.output, rec.applied)
    ideal = sensor.ideal
    predict = lp.prediction
    compensate = predict.compensate
    for k in range(last + 1):
        t = k * Tc
        lp.t = t
        q, dq = plant.q, plant.dq  # measure: the joint state
        rec_state(k, q, dq, est)
        check_state(q, dq, est)
        x, dx, z = measure(q, dq)  # measure: the true image and the target
        xd, dxd, ddxd = target(t)
        rec_measurement(k, x, dx, z, xd, dxd)
        check_depth(z)
        xm, dxm = sensor(k, x, dx)  # measure: what the camera delivers
        rec_delivered(k, xm, dxm)
        if ideal:
            res, cmd, rates = control(t, q, dq, xm, dxm, xd, dxd, ddxd)  # control
        else:
            arrived = np.isfinite(xm).all() and np.isfinite(dxm).all()
            if compensate:  # robust mode: every frame moved forward by its age
                xp, dxp = (predict.at(k, q, dq, xd, xm, dxm, sensor.delivered_k) if arrived
                           else predict.at(k, q, dq, xd))
            elif arrived:
                predict.measured(xm, dxm, sensor.delivered_k)
                xp, dxp = xm, dxm
            else:
                xp, dxp = predict(q, dq, xd)
            res, cmd, rates = control(t, q, dq, xp, dxp, xd, dxd, ddxd)  # control
            predict.step_result(res)
            if not arrived:  # no measurement: adaptation paused
                rates = np.zeros_like(rates)
        rec_output(k, cmd, res)
        check_output(cmd, rates, x, xd)
        rec_applied(k, hold(cmd))  # hold
        if k == last:
            break
        est = est + Tc * rates  # integrate: estimates, forward Euler
        set_estimates(est)
        advance(Tc)  # integrate: the plant under the held command
        if bar is not None:
            bar.update(t)


class _ClosedLoop:
    """The continuous-time closed loop ``f(t, q, y) -> (dq, dy)`` for :func:`rk4_step`, with
    ``y = [dq, estimates]``, or ``y = estimates`` when the joint velocity is the command (ideal
    velocity servo: ``dq`` is then the command of the previous evaluation, which breaks the
    algebraic loop ``dq = command(dq)``).

    Attributes:
        command: the latest command (ideal servo: the joint velocity) [rad/s].
        out: the latest evaluation's ``(x, dx, z, x_d, dx_d, result, command, rates)``.
    """

    def __init__(self, lp: Loop, plant: SimulatedPlant, dq0: np.ndarray):
        self.lp = lp
        self.plant = plant
        self.nv = dq0.size
        self.has_v = plant.velocity_is_state
        self.off = self.nv if self.has_v else 0
        self.command = dq0.copy()
        self.out = None

    def state(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(dq, estimates)`` of the integrated vector ``y``."""
        return (y[:self.nv] if self.has_v else self.command), y[self.off:]

    def __call__(self, t: float, q: np.ndarray, y: np.ndarray):
        lp = self.lp
        lp.t_eval = t
        dq, est = self.state(y)
        lp.port.set_estimates(est)
        x, dx, z = lp.measure(q, dq)  # measure
        lp.guard.depth(z)  # check
        xd, dxd, ddxd = lp.target(t)
        res, cmd, rates = lp.port.control(t, q, dq, x, dx, xd, dxd, ddxd)  # control
        self.out = (x, dx, z, xd, dxd, res, cmd, rates)
        if self.has_v:
            return dq, np.concatenate((self.plant.acceleration(q, dq, cmd), rates))
        self.command = cmd
        return cmd, rates


def _continuous(lp: Loop, est0: np.ndarray) -> None:
    """The continuous-time closed loop, recorded every period; RK4 of ``[q, dq, estimates]``."""
    plant, guard, rec = lp.plant, lp.guard, lp.record
    f = _ClosedLoop(lp, plant, plant.dq)
    y = np.concatenate((plant.dq, est0)) if f.has_v else est0
    q, model, h, substeps = plant.q, plant.model, lp.integrator_step, lp.substeps
    Tc, last, bar = lp.period, lp.n_periods, lp.progress
    for k in range(last + 1):
        t = k * Tc
        lp.t = t
        dq, est = f.state(y)
        rec.state(k, q, dq, est)
        guard.state(q, dq, est)
        k1 = f(t, q, y)  # measure, check and control at the instant
        x, dx, z, xd, dxd, res, cmd, rates = f.out
        rec.measurement(k, x, dx, z, xd, dxd)
        rec.delivered(k, x, dx)
        rec.output(k, cmd, res)
        guard.output(cmd, rates, x, xd)
        rec.applied(k, plant.hold(cmd))  # hold (for the record: RK4 saturates per stage)
        if k == last:
            break
        q, y = rk4_step(model, f, t, q, y, h, k1=k1)  # integrate
        for i in range(1, substeps):
            q, y = rk4_step(model, f, t + i * h, q, y, h)
        if bar is not None:
            bar.update(t)
    lp.port.set_estimates(y[f.off:].copy())
