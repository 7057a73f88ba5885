"""The servo loop: one of the paper's adaptive laws inside the user's own control loop.

:class:`ServoLoop` is what runs on a real arm (and what :func:`visadapt.servo.run_servo`
closes around a simulated one). It is built from what a user knows: the robot model (URDF),
a NOMINAL guess of the camera (the estimates start from it, never from the truth), the law,
the target image trajectory (in time since the start, or a set-point image) and the limits.
Per control tick the user calls :meth:`ServoLoop.update` with the time, the joint state and,
when the camera has delivered a new frame, the measured image points; it returns the command
to send (clipped to the limits, flagged) and the diagnostics. The loop

* starts where the arm is: :meth:`ServoLoop.start` takes the measured ``q`` and image at any
  time ``t0``; the gain ramp and the target run on ``t - t0``; in robust mode the desired
  trajectory blends from the measured image into the target, and unless given the gains are
  scaled to the arm at that start (:func:`~visadapt.laws.tuning.scaled_gains`);
* holds the law's state (:attr:`ServoLoop.state`, a :class:`~visadapt.laws.state.ControllerState`)
  and integrates it by forward Euler over the measured time between updates (at most
  ``max_step``); the sense and adapt phases are the simulator's (:mod:`visadapt.runtime.phases`);
* estimates the image velocity, holds or predicts between camera frames, and pauses the
  adaptation while the measurement is missing or stale (:class:`~.measurement.FrameTracker`);
  in robust mode (``LoopOptions.predict_image``) every frame is moved forward by the estimated
  image motion since its capture time (at most ``stale_after``): the simulator's latency
  compensation and image observer, the same code (:mod:`visadapt.runtime.prediction`);
* maps a driver's joint names and angles to the model (:class:`~.joints.JointMap`); with a
  :class:`~visadapt.drivers.Driver`, runs the safety supervisor (:mod:`~.supervisor`);
* stops with :class:`~visadapt.errors.Diverged` when the joint speed, the image error or the
  controller output leaves its bounds (the simulator's :class:`~visadapt.runtime.guard.Guard`);
* logs every update (:class:`~.log.ServoLog`); :meth:`ServoLoop.save` writes the
  simulator's ``summary.json`` and ``result.npz``; :attr:`ServoLoop.status` is its status;
* reports the error against the TASK target (``ServoCommand.error_px``) beside the error
  against the reference the law tracks (``ServoCommand.reference_error_px``);
* checks the output and applies the limits in one compiled call when every check passes
  clearly, else by the exact checks (:mod:`~.tick_limits`: the same command either way).
"""

from __future__ import annotations

import math
from time import perf_counter

import numpy as np
from numpy import ndarray
from numpy.linalg import LinAlgError

from ..errors import Diverged, InputError, NonFiniteInput, NotStarted, RuntimeFault, ShapeError
from ..runtime.guard import Abort, Guard
from ..runtime.phases import adapt
from ..runtime.port import ControllerPort
from ..runtime.prediction import compensation
from ..runtime.target import Target
from ..runtime.trajectories import Blend
from .build import LawSetup, command_limits
from .command import ServoCommand, within_limits
from .compensation import LatencyCompensation
from .joints import JointMap, check_state, measured_configuration, measured_velocity
from .log import ServoLog, counters, judged_status, log_result
from .measurement import FrameTracker, check_capture_time
from .safety import LoopSafety, driver_model, refuse_setup
from .tick_limits import TickLimits
from .warmup import warm_law

__all__ = ["ServoLoop", "ServoCommand"]

_F64 = np.dtype(float)


class ServoLoop:
    """One adaptive law in the user's control loop (module docstring).

    Args:
        robot: the :class:`~visadapt.model.robot.RobotModel` (its feature points are what the
            tracker measures, in this order).
        camera: the NOMINAL camera (:class:`~visadapt.camera.pinhole.PinholeCamera`): intrinsics and
            pose in the robot base frame, a guess; the estimates start from it.
        controller: "inverse-jacobian" (torque, eqs. 22-31), "transpose-jacobian" (torque,
            eqs. 35-38) or "kinematic" (joint velocity, eq. 39).
        target: the desired image trajectory ``target(t) -> (x_d, dx_d, ddx_d)`` (each (2N,)
            [px, px/s, px/s^2], ``t`` in seconds since :meth:`start`), or a set-point image
            (2N,) / (N, 2) [px].
        mode: "robust" (default) or "paper" (the published laws).
        control_period: the nominal period of :meth:`update` calls [s] (scales the gains).
        joint_names: the driver's joint names: ``q`` / ``dq`` are then the driver's angles
            [rad] and velocities [rad/s] in that order, and ``driver_command`` is filled.
            Without it ``q`` is the model configuration (nq,) (or one angle per DOF (nv,) when
            nq != nv) and ``dq`` (nv,).
        limits: command limits: None: the URDF's (``effort`` [N m] for torque laws,
            ``velocity`` [rad/s] for the kinematic law; non-positive or missing: none);
            False: none; a scalar or one value per joint; or a :class:`~.supervisor.Supervisor`
            that runs (with a ``driver``: one from the URDF and the driver unless False).
        setup: the law's regressors, estimates, gains (:class:`~.build.LawSetup`); default
            :meth:`LawSetup.nominal` (generic unknowns; the URDF's translations and inertias).
        velocity_filter, between_frames, stale_after: see :class:`~.measurement.FrameTracker`
            (``between_frames`` applies without the latency compensation).
        max_step: the longest time step the estimates integrate over [s] (default 10 periods).
        diverged: ``(max joint speed [rad/s], max image error [px])``: Diverged above (default:
            :func:`~.supervisor.diverged_thresholds`; without a supervisor 50 rad/s, 1e4 px).
        record: keep the log (:meth:`result`, :meth:`save`). driver: a
            :class:`~visadapt.drivers.Driver`: its period, joint names and command kind (a law
            it cannot take is refused); a gravity-free model copy if the robot compensates.

    Raises:
        InputError, ShapeError: bad arguments (naming them and what is valid); a target
            outside the image at t = 0 (TrajectoryOutsideImage).
    """

    def __init__(self, robot, camera, controller: str = "inverse-jacobian", *, target,
                 mode: str = "robust", control_period: float = 0.001, joint_names=None,
                 limits=None, setup: LawSetup | None = None, velocity_filter: float = 0.02,
                 between_frames: str = "hold", stale_after: float = 0.25,
                 max_step: float | None = None, diverged=None, record: bool = True,
                 driver=None):
        if driver is not None:
            robot = driver_model(robot, driver)
            control_period, joint_names = driver.period, list(driver.joint_names)
        Tc = float(control_period)
        if not (math.isfinite(Tc) and Tc > 0):
            raise InputError(f"control_period must be a positive number of seconds, got {control_period!r}")
        self.robot, self.camera, self.control_period = robot, camera, Tc
        self.setup = setup or LawSetup.nominal(robot, camera, controller, mode=mode)
        self.setup.check(robot, controller, mode)
        self.kind_name, self.command_kind = controller, self.setup.command_kind
        self.target_spec = self.setup.target(target, 2 * robot.n_features)
        refuse_setup(camera, target_points=self.target_spec(0.0)[0])  # (outside the image)
        self.joints = JointMap(robot, joint_names) if joint_names is not None else None
        self._plain = self.joints is None
        self._gather, self._order = ((slice(None) if robot.nq == robot.nv else None, None)
                                     if self._plain else self.joints.fast_indices())
        self._d_shape = (robot.nv,) if self._plain else (self.joints.n_driver,)
        self.safety = LoopSafety.of(robot, camera, self.command_kind, driver, limits)
        limits = self.safety.command_limits() if self.safety is not None else limits
        self.limits = command_limits(robot.model, self.command_kind, limits)
        self._neg_limits, self._clips = -self.limits, bool(np.isfinite(self.limits).any())
        self._no_clip = np.zeros(robot.nv, dtype=bool)
        self._no_clip.flags.writeable = False
        self._inv_limits = np.where(np.isfinite(self.limits), 1.0 / self.limits, 0.0)
        self.frames = FrameTracker(2 * robot.n_features, velocity_filter, between_frames,
                                   stale_after)
        self._between_predict = self.frames.predict
        self.max_step = 10 * Tc if max_step is None else float(max_step)
        self._cap_tol = 1e-6 * Tc  # a capture time this far after the tick: its rounding
        speed, err = diverged or (self.safety.thresholds() if self.safety else (50.0, 1e4))
        self.guard = Guard(speed, err, -math.inf)
        self._max_speed2 = self.guard.max_speed2
        self._fast = TickLimits(self.limits, self.guard, self.safety,
                                self.setup.options.get("backend", "auto"))
        self._within = self._fast.state_within  # (None: numpy's state test only)
        self.record = bool(record)
        self.controller = self.log = self.state = None  # (the law's state: start)
        self.warm_seconds, self.compiled_kernels = warm_law(self.setup, controller,
                                                            self.target_spec, Tc)
        self._started, self.run_status, self._judged = False, "not started", None

    def configuration(self, q) -> np.ndarray:
        """The model configuration (nq,) of a measured ``q`` (driver angles with
        ``joint_names``; else the configuration, or one angle per DOF when nq != nv)."""
        return measured_configuration(self.robot, self.joints, q)

    def velocity(self, dq) -> np.ndarray:
        """The model's ``dq`` (nv,) [rad/s] of a measured joint velocity."""
        return measured_velocity(self.robot, self.joints, dq)

    # -- start ---------------------------------------------------------------------------------
    def start(self, q, x, t: float = 0.0) -> None:
        """Start at time ``t`` [s] (any clock) from the measured configuration ``q`` and image
        points ``x`` (2N,) [px]: builds the controller (gains scaled here unless given), the
        desired trajectory from ``x`` (robust mode) and a fresh log. Calling it again restarts.

        Raises:
            ShapeError, NonFiniteInput: bad q or x (x must be a good frame).
        """
        if not math.isfinite(t):
            raise NonFiniteInput("t")
        q = self.configuration(q)
        x = np.array(x, dtype=float)
        if x.shape != (2 * self.robot.n_features,):
            raise ShapeError("x (measured image points)", (2 * self.robot.n_features,), x.shape)
        if not np.isfinite(x).all():
            raise NonFiniteInput("x (the start needs a measured image)")
        if self.safety is not None:
            self.safety.start(t, q, self.target_spec(0.0)[0])
        self.frames.reset()
        self.frames.frame(x, t)
        self._x_used = x
        self.controller, trajectory, self.loop_options = self.setup.build(
            self.kind_name, q, x, self.target_spec, self.control_period)
        self.target = Target(trajectory, x.size)
        # the task target behind robust mode's blend (None: the reference is the task)
        self.task = trajectory.target if isinstance(trajectory, Blend) else None
        self.port = ControllerPort(self.controller, self.robot.nv)
        state = self.port.initial_state()
        self.est0 = np.array(state.estimates)
        self.state = self.port.begin(state, t, q, x, self.target(0.0)[0])
        self._step = self.port.step_unchecked
        on, tau = compensation(self.loop_options)
        self._comp = LatencyCompensation(self.control_period, tau, self.loop_options.observer_bias,
                                         t) if on else None
        self.frames.predict = self._between_predict and not on  # (compensation predicts)
        self.t0 = self._t_last = float(t)
        self._rates, self._missing = None, False
        self.updates = 0
        self.clipped_updates = 0
        self.wall = 0.0
        self.log = ServoLog(self.robot.nq, self.robot.nv, self.robot.n_features,
                            self.est0.size, self.command_kind == "torque",
                            compiled=self._within is not None) if self.record else None
        self._started = True
        self.run_status, self._judged = "ok", None

    # -- the control tick ------------------------------------------------------------------------
    def update(self, t: float, q, dq, x=None, dx=None, *, x_time: float | None = None
               ) -> ServoCommand:
        """One control tick at time ``t`` [s] (after the previous one; the first may be at
        the start time).

        Args:
            q [rad], dq [rad/s]: the measured joint state (see ``joint_names``).
            x: a NEW camera frame's image points (2N,) [px], or None when no frame arrived
                since the last tick (the latest is then held or predicted); NaN entries: the
                tracker lost the feature (a missing frame: counted, adaptation paused).
            dx: the tracker's image velocity (2N,) [px/s] (default: with the latency
                compensation the model image velocity, else the filtered difference).
            x_time: the frame's capture time [s] on the same clock as ``t`` (default ``t``;
                give it when the camera's latency is known).

        Returns :class:`ServoCommand`.

        Raises:
            NotStarted: before :meth:`start`. InputError: time not increasing or not finite,
                bad shapes. InvalidTiming: ``x_time`` not finite or after ``t`` (a frame
                captured before the previous frame's is skipped and counted instead:
                ``counters()["out_of_order_frames"]``).
            Diverged: the joint speed, the image error or the controller's output left its
                bounds (stop the arm; :meth:`result` keeps the log).
        """
        if not self._started:
            raise NotStarted("servo loop (call start(q, x, t) first)")
        t = float(t)
        t_last = self._t_last
        if not ((t > t_last or (t == t_last and self.updates == 0)) and t < math.inf):
            if not math.isfinite(t):
                raise NonFiniteInput("t")
            raise InputError(f"update times must increase (the first may equal the start "
                             f"time): t = {t!r} after {t_last!r}")
        t_cap = None if x is None else (t if x_time is None
                                        else check_capture_time(x_time, t, self._cap_tol))
        wall0 = perf_counter()
        comp = self._comp
        if comp is not None:  # the tick times, for the frames' capture instants
            comp.tick(self.updates, t)
        q, dq = self._joint_state(t, q, dq)
        if self.safety is not None and self.safety.stopped is not None:
            return self.safety.hold(self, t, q, dq)
        xm, dxm, fresh, seen = self._measure(t, x, dx, t_cap)
        state = self.state
        if self._rates is not None:  # adapt: forward Euler over the elapsed time
            state = self.state = adapt(state, self._rates, min(t - t_last, self.max_step))
        self._t_last = t
        k = self.updates
        xd, dxd, ddxd = self.target(t - self.t0)
        xc, dxc = xm, dxm
        if comp is not None:  # sense: the frame moved forward by its age
            xc, dxc, state = comp.sense(state, k, dq, xm, dxm,  # (age capped: stale_after)
                                        min(t - t_last, self.frames.stale_after), self._missing)
        self.state = state
        try:
            if k:
                res = self._step(state, t, q, dq, xc, dxc, xd, dxd, ddxd)
                cmd, rates = res.command, res.rates
            else:  # the first tick through the port: it checks the output's types and sizes
                res, cmd, rates = self.port.control(state, t, q, dq, xc, dxc, xd, dxd, ddxd)
            if (fast := self._fast(self, t, q, dq, cmd, rates, xc, xd)) is None:  # (exact)
                self.guard.output(cmd, rates, xc, xd)
        except (RuntimeFault, LinAlgError) as exc:
            self._abort(t, f"controller {type(exc).__name__}: {exc}")
        except Abort as ab:
            self._abort(t, ab.reason)
        if comp is not None:
            comp.observe(res)
        self._rates = rates if (adapting := fresh and not self._missing) else None
        sent, clipped = self._limited(cmd, t, q, dq) if fast is None else fast
        self._x_used = xc
        if self.log is not None:
            self.log.row(t - self.t0, q, dq, state.estimates, xm, dxm, xd, dxd, cmd, res, sent)
        self.updates = k + 1
        driver = (sent[self._order] if self._order is not None else None if self._plain
                  else self.joints.to_driver(sent))
        self.wall += perf_counter() - wall0
        return ServoCommand(sent, driver, self.command_kind, clipped, xc, dxc, xd, seen,
                            adapting, res, self.task, t - self.t0, self.safety and self.safety.stopped)

    def _joint_state(self, t: float, q, dq):
        """The model's ``(q, dq)`` of the measured joint state, checked: float arrays of the
        model's sizes pass as they are (used within this call only; the log copies them),
        anything else is converted; a non-finite or too fast state stops here."""
        gather = self._gather  # (the driver's order to the model's; plain: all, a view)
        if (gather is not None and type(q) is ndarray and type(dq) is ndarray
                and q.dtype is _F64 and dq.dtype is _F64 and q.shape == dq.shape == self._d_shape):
            if type(gather) is not slice:  # (the model's order: the arrays as they are)
                q, dq = q[gather], dq[gather]  # (non-finite: raised by _check_state, as here)
        else:
            q, dq = self.configuration(q), self.velocity(dq)
        within = self._within  # (compiled: the clear case in one call; else numpy's test)
        try:
            if within is not None and within(q, dq, self._max_speed2):
                return q, dq
        except TypeError:  # arrays of other types (read-only, strided): numpy's test
            pass
        if not (dq.dot(dq) <= self._max_speed2 and math.isfinite(q.dot(q))):  # (NaN fails)
            check_state(self, t, q, dq)
        return q, dq

    def _measure(self, t: float, x, dx, t_cap):
        """``(x, dx, fresh, seen)``: the tracker's image at tick ``t`` after a new frame ``x``
        (None: none) captured at ``t_cap``; ``seen`` says whether it is "new", "held",
        "predicted" or "stale"; a lost frame (NaN) marks the measurement missing."""
        frames, seen = self.frames, "held"
        if x is not None and self.safety and not self.safety.frame(t_cap, x, self._x_used):
            x = None  # an outlier: dropped (counted)
        if x is not None:
            if frames.frame(x, t_cap, dx):
                self._missing, seen = False, "new"
                if self._comp is not None:
                    self._comp.frame(self.updates, t, t_cap, dx is None)
            elif frames.missed and self.updates and not np.isfinite(np.asarray(x, float)).all():
                self._missing = True  # (on the first tick the start frame is still held)
        xm, dxm, fresh = frames.at(t)
        if not fresh:
            seen = "stale"
        elif seen == "held" and (frames.predict or self._comp is not None):
            seen = "predicted"
        return xm, dxm, fresh, seen

    def _limited(self, cmd, t: float, q, dq):
        """``(sent, clipped)``: the command within the limits and the supervisor's."""
        sent, clipped = cmd, self._no_clip
        if self._clips and not within_limits(cmd, self._inv_limits, self.limits):
            sent = np.minimum(np.maximum(cmd, self._neg_limits), self.limits)
            self.clipped_updates += 1
            clipped = sent != cmd
        if self.safety is not None:
            return self.safety.command(self, t, q, dq, cmd, sent, clipped)
        return sent, clipped

    def _abort(self, t: float, reason: str):  # (a safety stop latches)
        self.run_status = f"aborted: {reason} at t = {t - self.t0:.4f} s"
        if self.safety is not None:
            self.safety.latch(reason)
        raise Diverged(reason, t - self.t0) from None

    def reset(self, q, x, t: float) -> None:
        """Clear a latched safety stop and :meth:`start` again from ``q`` [rad], ``x`` [px]
        at ``t`` [s]."""
        if self.safety is not None and self.safety.state is not None:
            self.safety.reset(t, self.configuration(q))
        self.start(q, x, t)

    # -- results -------------------------------------------------------------------------------
    @property
    def estimates(self) -> np.ndarray:
        """The current estimates [a_d_hat, a_z_hat, a_zperp_hat] (a copy)."""
        return np.array(self.state.estimates)

    def counters(self) -> dict:
        """Frames received, missed, out of order and dropped as outliers, stale control
        instants, clipped and supervisor-limited updates (:func:`~.log.counters`)."""
        return counters(self)

    @property
    def status(self) -> str:
        """The saved summary's status ("ok", "degraded: ...", "aborted: ..."), judged from the
        log when read (:func:`~.log.judged_status`, cached); ``run_status``: the loop's own."""
        return judged_status(self)

    def result(self):
        """The log as a :class:`~visadapt.sim.SimulationResult` (one row per update;
        ``x`` is the measurement unless a simulation recorded the truth).

        Raises:
            InputError: ``record=False``, or nothing recorded yet.
        """
        return log_result(self, checked=True)

    def save(self, folder: str) -> str:
        """Write the log's ``summary.json`` and ``result.npz`` into ``folder`` (the format of
        a simulation, :meth:`visadapt.sim.SimulationResult.save`); returns it."""
        return self.result().save(folder)

    @classmethod
    def from_scenario(cls, scenario, controller: str, **kwargs) -> ServoLoop:
        """The loop of a :class:`~visadapt.experiments.scenarios.base.Scenario` (its set-up and blended
        trajectory): closed around its plant it reproduces :func:`~visadapt.experiments.scenarios.base.run`."""
        setup = LawSetup.from_scenario(scenario, controller)
        kw = dict(target=scenario.trajectory, mode=scenario.mode,
                  control_period=scenario.control_period, setup=setup,
                  limits=scenario.torque_limits)
        kw.update(kwargs)
        return cls(scenario.robot, scenario.camera_estimated or scenario.camera, controller, **kw)
