"""The closed loop's time loop: at each control instant the phases, in this order,

* **measure**: the plant's joint state, the camera's true image measurement and the target,
  then what the (possibly imperfect) camera delivers;
* **check**: the bounds (:class:`~visadapt.runtime.guard.Guard`) after each phase whose
  output they bound;
* **control**: one controller step (:class:`~visadapt.runtime.port.ControllerPort`);
* **hold**: the plant holds the command (saturated) until the next instant;
* **integrate**: the estimates (forward Euler, sampled mode) and the plant over the period;
* **record**: each phase's output goes to the :class:`~visadapt.runtime.recorder.Recorder`
  as soon as it exists, so an aborted instant keeps what it produced before the abort.

**A missing measurement** (the camera lost the frame: ``x`` and ``dx`` NaN, see
:class:`~visadapt.sim.sensors.CameraSensor`) is a normal input, never an error:
:mod:`visadapt.runtime.prediction` stands in for the camera from the
estimated model (``x`` integrated with ``dx_i = (J*^ dq)_i / z_hat_i``, the law's own J*^
and depths of its latest step), the controller steps on the
prediction, and the estimate rates are zeroed (adaptation pauses: no gradient step on an
error nobody measured). Each such instant is counted (``measurement_missing_steps``).

The law's state (:class:`~visadapt.laws.state.ControllerState`: the estimates live there only)
and the observer's (:class:`~visadapt.runtime.prediction.Observer`) are values the loop
threads from one instant to the next (with the latest step's result, the prediction's model);
the sense and adapt phases are the functions of :mod:`visadapt.runtime.phases` the deployment
loop runs too.

In ``"continuous"`` mode the measure, check and control phases run inside every RK4 stage
(:class:`_ClosedLoop`), which integrates ``[q, dq, estimates]`` with the plant's model; each
stage steps the law on a state with that stage's estimates.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import numpy as np

from ..camera.features import FeatureMeasurement
from ..laws.state import ControllerState
from ..runtime.guard import Abort, Guard
from ..runtime.phases import adapt, sense
from ..runtime.port import ControllerPort
from ..runtime.prediction import Prediction
from ..runtime.recorder import Recorder
from ..runtime.target import Target
from .integrators import rk4_step
from .plant import Plant, SimulatedPlant
from .sensors import CameraSensor

__all__ = ["Loop", "Progress", "run_loop", "sampled_instants", "aborted"]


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


def run_loop(loop: Loop, mode: str, state: ControllerState) -> tuple[str, ControllerState]:
    """Run ``loop`` from the plant's current state and the law's initial ``state``.

    Returns:
        ``(status, final state)``: the status ``"ok"``, or ``"aborted: <reason> at t = <t>
        s"`` (the final state then holds the last recorded estimates).
    """
    box = [state]
    with np.errstate(all="ignore"):
        try:
            (_sampled if mode == "sampled" else _continuous)(loop, box)
        except Abort as ab:
            return aborted(loop, box, ab), box[0]
    return "ok", box[0]


def aborted(loop: Loop, box: list, ab: Abort) -> str:
    """The status of ``loop`` stopped by ``ab``; ``box[0]`` (the law's state) then holds the
    last recorded estimates when they are finite."""
    rec = loop.record
    last = rec.last
    if last >= 0 and np.isfinite(rec.estimates[last]).all():
        box[0] = box[0].with_estimates(rec.estimates[last])
    return f"aborted: {ab.reason} at t = {max(loop.t, loop.t_eval):.4f} s"


def _sampled(lp: Loop, box: list) -> None:
    """The digital controller (:func:`sampled_instants`), the plant advanced alone."""
    advance, Tc = lp.plant.advance, lp.period
    for _ in sampled_instants(lp, box):
        advance(Tc)  # integrate: the plant under the held command


def sampled_instants(lp: Loop, box: list):
    """The digital controller: one step per instant, zero-order hold, forward-Euler estimates.
    A generator: it yields once per control period, after the hold and the adapt phase, when
    the plant must be advanced over the period under its held command (by the caller: alone
    with :meth:`~visadapt.sim.plant.Plant.advance`, or with other starts in
    :mod:`visadapt.sim.batch`); it returns after the last instant. A bound left raises
    :class:`~visadapt.runtime.guard.Abort` out of it. ``box[0]``: the law's state, kept
    current (the caller reads it after an abort)."""
    plant, port, guard, rec = lp.plant, lp.port, lp.guard, lp.record
    measure, sensor, target = lp.measure, lp.sensor, lp.target
    Tc, last, bar = lp.period, lp.n_periods, lp.progress
    # the phases as local names (this loop runs every few ms of simulated time)
    control, hold = port.control, plant.hold
    check_state, check_depth, check_output = guard.state, guard.depth, guard.output
    rec_state, rec_measurement, rec_delivered, rec_output, rec_applied = (
        rec.state, rec.measurement, rec.delivered, rec.output, rec.applied)
    ideal = sensor.ideal
    predict = lp.prediction
    compensate = predict.compensate
    obs = None if ideal else predict.initial()  # the observer's state, threaded as the law's
    res = None  # the latest step's result: the prediction's model (J*^, z_hat)
    state = box[0]
    for k in range(last + 1):
        t = k * Tc
        lp.t = t
        q, dq = plant.q, plant.dq  # measure: the joint state
        est = state.estimates
        rec_state(k, q, dq, est)
        check_state(q, dq, est)
        x, dx, z = measure(q, dq)  # measure: the true image and the target
        xd, dxd, ddxd = target(t)
        rec_measurement(k, x, dx, z, xd, dxd)
        check_depth(z)
        xm, dxm = sensor(k, x, dx)  # measure: what the camera delivers
        rec_delivered(k, xm, dxm)
        arrived = True
        if ideal:
            xp, dxp = xm, dxm
        else:  # sense
            arrived = np.isfinite(xm).all() and np.isfinite(dxm).all()
            if compensate:  # robust mode: every frame moved forward by its age
                xp, dxp, obs, state = (sense(predict, obs, res, state, k, dq, xm, dxm,
                                             sensor.delivered_k)
                                       if arrived else sense(predict, obs, res, state, k, dq))
            elif arrived:
                obs = predict.measured(obs, xm, dxm)
                xp, dxp = xm, dxm
            else:
                xp, dxp, obs = predict.hold(obs, res, dq)
        if k == 0:  # the start: the first control instant and its measurement
            state = box[0] = port.begin(state, t, q, xp, xd)
        res, cmd, rates = control(state, t, q, dq, xp, dxp, xd, dxd, ddxd)  # control
        if not (ideal or arrived):  # no measurement: adaptation paused
            rates = np.zeros_like(rates)
        box[0] = state
        rec_output(k, cmd, res)
        check_output(cmd, rates, x, xd)  # guard
        rec_applied(k, hold(cmd))  # hold
        if k == last:
            break
        state = box[0] = adapt(state, rates, Tc)  # adapt: estimates, forward Euler
        yield k  # integrate: the plant under the held command (by the caller)
        if bar is not None:
            bar.update(t)


class _ClosedLoop:
    """The continuous-time closed loop ``f(t, q, y) -> (dq, dy)`` for :func:`rk4_step`, with
    ``y = [dq, estimates]``, or ``y = estimates`` when the joint velocity is the command (ideal
    velocity servo: ``dq`` is then the command of the previous evaluation, which breaks the
    algebraic loop ``dq = command(dq)``). Each stage steps the law on the state with that
    stage's estimates (a new value: nothing is written into the controller).

    Attributes:
        state: the law's state (its estimates replaced at each stage).
        command: the latest command (ideal servo: the joint velocity) [rad/s].
        out: the latest evaluation's ``(x, dx, z, x_d, dx_d, result, command, rates)``.
    """

    def __init__(self, lp: Loop, plant: SimulatedPlant, dq0: np.ndarray, state: ControllerState):
        self.lp = lp
        self.plant = plant
        self.nv = dq0.size
        self.has_v = plant.velocity_is_state
        self.off = self.nv if self.has_v else 0
        self.command = dq0.copy()
        self.out = None
        self.state = state
        self.begun = False

    def split(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(dq, estimates)`` of the integrated vector ``y``."""
        return (y[:self.nv] if self.has_v else self.command), y[self.off:]

    def __call__(self, t: float, q: np.ndarray, y: np.ndarray):
        lp = self.lp
        lp.t_eval = t
        dq, est = self.split(y)
        state = self.state = self.state._replace(estimates=est)
        x, dx, z = lp.measure(q, dq)  # measure
        lp.guard.depth(z)  # check
        xd, dxd, ddxd = lp.target(t)
        if not self.begun:  # the start: the first control instant and its measurement
            state = self.state = lp.port.begin(state, t, q, x, xd)
            self.begun = True
        res, cmd, rates = lp.port.control(state, t, q, dq, x, dx, xd, dxd, ddxd)  # control
        self.out = (x, dx, z, xd, dxd, res, cmd, rates)
        if self.has_v:
            return dq, np.concatenate((self.plant.acceleration(q, dq, cmd), rates))
        self.command = cmd
        return cmd, rates


def _continuous(lp: Loop, box: list) -> None:
    """The continuous-time closed loop, recorded every period; RK4 of ``[q, dq, estimates]``."""
    plant, guard, rec = lp.plant, lp.guard, lp.record
    f = _ClosedLoop(lp, plant, plant.dq, box[0])
    est0 = np.array(box[0].estimates)
    y = np.concatenate((plant.dq, est0)) if f.has_v else est0
    q, model, h, substeps = plant.q, plant.model, lp.integrator_step, lp.substeps
    Tc, last, bar = lp.period, lp.n_periods, lp.progress
    for k in range(last + 1):
        t = k * Tc
        lp.t = t
        dq, est = f.split(y)
        rec.state(k, q, dq, est)
        guard.state(q, dq, est)
        k1 = f(t, q, y)  # measure, check and control at the instant
        box[0] = f.state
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
        box[0] = f.state
        if bar is not None:
            bar.update(t)
    box[0] = f.state.with_estimates(y[f.off:].copy())
