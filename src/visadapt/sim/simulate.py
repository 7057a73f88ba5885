"""Closed-loop simulation of a controller on the true arm and camera.

Two ways to run the paper's "sampling period 5 ms" (paper_3dof_model.md section 7):

* ``mode="sampled"``: a digital controller. Every control period the camera is read, the
  controller steps once, its command is held (zero-order hold) and its estimates are updated
  by forward Euler, ``a_hat += period * rates``. The plant is integrated by RK4 at
  ``integrator_step`` in between.
* ``mode="continuous"``: the continuous-time closed loop. The controller is evaluated at every
  RK4 stage and its estimates are integrated together with the plant state
  ``[q, dq, a_hat]``; ``control_period`` is then only the recording period.

A run that leaves its bounds (non-finite state, joint speed or image error above a bound, a
feature point at or behind the camera, a runtime fault in the controller) stops with status
``"aborted: <reason>"`` and returns everything recorded until then; it never raises for these.
Inside the loop numpy floating-point warnings are silenced (``np.errstate``): the guard
checks the state and the controller output for non-finite values instead.

The run is assembled from parts, one module each: the plant (:mod:`.plant`, any
:class:`~visadapt.sim.plant.Plant` can take the Pinocchio plant's place), the camera
(:mod:`.sensors`), the target (:mod:`.target`), the controller port (:mod:`.port`), the bounds
(:mod:`.guard`), the records (:mod:`.recorder`) and the time loop over the phases measure,
control, hold, integrate, record and check (:mod:`.loop`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..camera.features import FeatureMeasurement
from ..errors import InputError, InvalidTiming, as_vector
from ..runtime.guard import Guard
from ..runtime.options import LoopOptions
from ..runtime.port import ControllerPort
from ..runtime.prediction import Prediction, compensation
from ..runtime.recorder import Recorder, joint_limit_violation, outside_image
from ..runtime.result import SimulationResult
from ..runtime.target import Target
from .governor import ReferenceGovernor
from .loop import Loop, Progress, run_loop
from .plant import Plant, SimulatedPlant, make_plant
from .sensors import CameraSensor, SensorModel

__all__ = ["simulate", "check_timing", "Bounds", "prepare_run", "finish_run"]

MODES = ("sampled", "continuous")


def check_timing(duration: float, control_period: float, integrator_step: float) -> tuple[int, int]:
    """Validate the timing (``duration``, ``control_period``, ``integrator_step`` [s]); return
    (number of control periods, integrator steps per period).

    Raises:
        InvalidTiming: non-positive values, ``control_period`` not an integer multiple of
            ``integrator_step``, or a duration shorter than one control period.
    """
    for name, value in (("duration", duration), ("control_period", control_period),
                        ("integrator_step", integrator_step)):
        v = float(value)
        if not (np.isfinite(v) and v > 0):
            raise InvalidTiming(f"{name} must be a positive finite number of seconds, "
                                f"got {value!r}")
    ratio = control_period / integrator_step
    steps = int(round(ratio))
    if steps < 1 or abs(ratio - steps) > 1e-9 * max(1.0, ratio):
        raise InvalidTiming(
            f"control_period {control_period} s must be an integer multiple of integrator_step "
            f"{integrator_step} s (ratio {ratio:.6g})"
        )
    n_periods = int(np.floor(duration / control_period + 1e-9))
    if n_periods < 1:
        raise InvalidTiming(f"duration {duration} s is shorter than one control period "
                            f"{control_period} s")
    return n_periods, steps


@dataclass(frozen=True)
class Bounds:
    """When a simulated run stops with status ``"aborted: ..."`` (:class:`~visadapt.runtime.guard.Guard`).

    Attributes:
        max_joint_speed: abort when ``max |dq|`` exceeds it [rad/s] (> 0).
        max_error_px: abort when ``|x - x_d|`` exceeds it [px] (> 0).
        min_depth: abort when a feature depth is at or below it [m].
    """

    max_joint_speed: float = 50.0
    max_error_px: float = 1.0e4
    min_depth: float = 0.0

    def guard(self) -> Guard:
        """A fresh :class:`~visadapt.runtime.guard.Guard` of these bounds (it checks them:
        :class:`~visadapt.errors.InputError` for a non-positive speed or error bound)."""
        return Guard(self.max_joint_speed, self.max_error_px, self.min_depth)


def simulate(
    robot,
    camera,
    controller,
    trajectory,
    q0,
    dq0=None,
    duration: float = 30.0,
    control_period: float = 0.005,
    integrator_step: float = 0.001,
    mode: str = "sampled",
    sensors: SensorModel | None = None,
    torque_limits=None,
    bounds: Bounds | None = None,
    plant: Plant | None = None,
    loop: LoopOptions | None = None,
    progress: bool = False,
) -> SimulationResult:
    """Run ``controller`` on the true ``robot`` seen by the true ``camera``.

    Args:
        robot: the TRUE arm (:class:`~visadapt.model.robot.RobotModel`); its inertias drive the plant.
        camera: the TRUE camera (:class:`~visadapt.camera.pinhole.PinholeCamera`).
        controller: object with ``command_kind`` ("torque" / "velocity"), ``name``,
            ``estimates``, ``set_estimates(v)``, ``split_estimates(v)`` and
            ``step(t, q, dq, x, dx, x_d, dx_d, ddx_d) -> StepResult``.
        trajectory: ``trajectory(t) -> (x_d, dx_d, ddx_d)``, each (2N,) [px, px/s, px/s^2].
        q0: initial configuration (nq,) (or one angle per DOF (nv,) if nq != nv) [rad].
        dq0: initial joint velocity (nv,) [rad/s] (default 0).
        duration: simulated time [s] (rounded down to whole control periods).
        control_period: controller period [s] (sampled) / recording period (continuous).
        integrator_step: RK4 step [s]; ``control_period`` must be an integer multiple of it.
        mode: "sampled" (ZOH + forward-Euler estimates) or "continuous" (see module doc).
        sensors: camera realism (:class:`SensorModel`); ``None``: ideal. Sampled mode only.
        torque_limits: ``None``: ``model.effortLimit`` where finite; ``False``: none; or a
            scalar / per-joint array [N m]. Commands beyond them are clipped and counted.
        bounds: when the run aborts (:class:`Bounds`; default ``Bounds()``).
        plant: the arm to drive instead of the Pinocchio plant of ``robot`` (a
            :class:`~visadapt.sim.plant.Plant` of the controller's command kind; a
            :class:`~visadapt.sim.plant.SimulatedPlant` in continuous mode), e.g. a
            :class:`~visadapt.sim.plant.VelocityPlant` with a servo lag. It applies its own
            limits and, in sampled mode, its own integration: ``torque_limits`` must stay
            ``None``. ``robot`` remains the arm the camera sees. With the built-in ideal
            velocity servo, ``dq`` passed to the controller (and recorded) is the joint
            velocity just before the instant: the previous held command (sampled), or the
            command of the previous RK4 stage (continuous; this breaks the algebraic loop
            ``dq = command(dq)``, exact for laws whose command does not use ``dq``).
        loop: the loop's own options (:class:`~visadapt.runtime.options.LoopOptions`:
            latency compensation, image observer, torque stop, governor); default all off
            (a scenario's run passes robust mode's, ``Scenario.loop_options``).
        progress: print a progress bar on stderr.

    Returns:
        :class:`SimulationResult` with one row per control instant ``0, T, ..., K T``.

    Raises:
        InvalidTiming, ShapeError, NonFiniteInput, InputError: bad arguments (never for a
            run that diverges: that returns with status "aborted: ...").
    """
    run, state0, start = prepare_run(robot, camera, controller, trajectory, q0, dq0, duration,
                                     control_period, integrator_step, mode, sensors,
                                     torque_limits, bounds, plant, loop, progress)
    wall0 = time.perf_counter()
    status, state = run_loop(run, mode, state0)
    return finish_run(run, (robot, camera, trajectory, mode), start, status,
                      time.perf_counter() - wall0, state)


def prepare_run(robot, camera, controller, trajectory, q0, dq0, duration, control_period,
                integrator_step, mode, sensors, torque_limits, bounds, plant, loop,
                progress) -> tuple[Loop, object, tuple]:
    """The checked arguments of :func:`simulate` (the same, in its order and units: ``q0``
    [rad], ``duration``, ``control_period`` and ``integrator_step`` [s]) as a run ready to
    loop: ``(loop, the law's initial state, (q0, dq0, estimates0))``, the plant reset at the
    start. Raises what :func:`simulate` raises for bad arguments."""
    if mode not in MODES:
        raise InputError(f"mode must be one of {MODES}, got {mode!r}")
    n_periods, substeps = check_timing(duration, control_period, integrator_step)
    timing = (n_periods, substeps, float(control_period), float(integrator_step))
    q0, dq0 = _initial_state(robot, q0, dq0)
    target = Target(trajectory, 2 * robot.n_features)
    port = ControllerPort(controller, robot.model.nv)
    plant = _plant(plant, robot, port.kind, mode, torque_limits, timing[3])
    state0 = port.initial_state()
    run = _assemble(robot, camera, port, target, timing, plant, _sensor_model(sensors, mode),
                    Bounds() if bounds is None else bounds, LoopOptions() if loop is None else loop,
                    progress)
    est0 = np.array(state0.estimates)
    run.plant.reset(q0, dq0)
    return run, state0, (q0, dq0, est0)


def finish_run(run: Loop, case: tuple, start: tuple, status: str, wall: float,
               state) -> SimulationResult:
    """The :class:`SimulationResult` of a run of :func:`prepare_run` that ended with
    ``status`` and the law's final ``state`` after ``wall`` [s] of looping; ``case`` is
    ``(robot, camera, trajectory, mode)`` and ``start`` what :func:`prepare_run` returned."""
    robot, camera, trajectory, mode = case
    run.port.finish(state)
    if run.progress is not None:
        run.progress.close(run.t)
    return _result(run, robot, camera, trajectory, mode, start, status, wall, state)


def _assemble(robot, camera, port: ControllerPort, target: Target, timing: tuple, plant: Plant,
              sensor_model: SensorModel, bounds: Bounds, options: LoopOptions,
              progress: bool) -> Loop:
    """The run's parts (:class:`~visadapt.sim.loop.Loop`): camera sensor and measurement,
    guard (with robust mode's torque stop and governor from ``options``), recorder and
    prediction (``port`` gave its initial state). ``timing`` is ``(control periods,
    integrator steps per period, control period [s], integrator step [s])``
    (:func:`check_timing`)."""
    n_periods, substeps, Tc, h = timing
    sensor = CameraSensor(sensor_model, Tc)
    guard = bounds.guard()
    if plant.kind == "torque" and options.torque_stop > 0 and hasattr(plant, "limits"):
        guard.stop_torque(plant.limits, options.torque_stop)  # runaway torques end the run
    target = _governed(target, options.governor, plant, Tc, guard)
    model = robot.model
    record = Recorder(n_periods + 1, Tc, model.nq, model.nv, robot.n_features,
                      port.n_estimates, torque=plant.kind == "torque")
    return Loop(plant, port, guard, record, FeatureMeasurement(robot, camera), sensor, target, Tc,
                h, substeps, n_periods, Progress(n_periods * Tc) if progress else None,
                _prediction(options, Tc, n_periods, sensor))


def _governed(target: Target, start: float, plant, period: float, guard: Guard) -> Target:
    """``target`` through the reference governor (``LoopOptions.governor`` = ``start`` > 0, a
    torque plant with finite limits; :mod:`visadapt.sim.governor`), fed each
    instant's command by ``guard``; else ``target`` unchanged."""
    lim = getattr(plant, "limits", None)
    if not (start > 0 and plant.kind == "torque" and lim is not None
            and np.isfinite(np.asarray(lim, dtype=float)).any()):
        return target

    gov = ReferenceGovernor(target.trajectory, lim, period, start=start)
    guard.governor = gov
    return Target(gov, target.size)


def _result(loop: Loop, robot, camera, trajectory, mode: str, start: tuple, status: str,
            wall: float, state) -> SimulationResult:
    """The run's :class:`SimulationResult`: the records, the estimates split by the
    controller's layout, the per-row flags and the metadata. ``start`` is ``(q0, dq0,
    estimates0)``; ``wall`` the loop's wall time [s]."""
    q0, dq0, est0 = start
    record, plant, guard, model = loop.record, loop.plant, loop.guard, robot.model
    n = record.last + 1
    sizes, parts = loop.port.split_history(est0, record.estimates[:n])
    metadata = {
        "controller": loop.port.name,
        "robot": getattr(robot, "name", "robot"),
        "command_kind": loop.port.kind,
        "mode": mode,
        "duration_s": loop.n_periods * loop.period,
        "control_period_s": loop.period,
        "integrator_step_s": loop.integrator_step,
        "wall_time_s": wall,
        "n_features": robot.n_features,
        "nq": model.nq,
        "nv": model.nv,
        "joint_names": list(getattr(robot, "joint_names", ())),
        "plant": plant.describe(),
        "sensors": loop.sensor.model.to_dict(),
        "max_joint_speed": guard.max_speed,
        "max_error_px": guard.max_error_px,
        "min_depth": guard.min_depth,
        "q0": q0.tolist(),
        "dq0": dq0.tolist(),
        "trajectory": type(trajectory).__name__,
        "estimate_sizes": sizes,
        "governor": guard.governor.describe() if guard.governor is not None else None,
        "sensor_events": {"frames": loop.sensor.frames, "dropped_frames": loop.sensor.dropped,
                          "measurement_missing_steps": loop.sensor.missing_steps},
        # over the commands handed to the plant: a command the torque stop refused (the
        # run's last row) is reported on its own
        "peak_command_over_limit": _peak_over_limit(
            plant, record.commands[:n - 1 if guard.refused_over_limit is not None else n]),
        "refused_command_over_limit": guard.refused_over_limit,
        "rank_loss_sigma": state.rank_loss,
    }
    return record.result(
        parts, saturated=plant.clipped(record.commands[:n]),
        outside=outside_image(camera, record.x[:n], robot.n_features),
        joint_limits=joint_limit_violation(model, record.q[:n]), status=status,
        metadata=metadata)


def _prediction(options: LoopOptions, Tc: float, n_periods: int, sensor: CameraSensor
                ) -> Prediction:
    """The loop's :class:`Prediction`: latency compensation as the loop options ask; the
    observer only for a camera slower than the control loop (a frame at every
    instant is averaged by the law's own bandwidth: the observer's model bias was measured
    to cost more there, e.g. paper case, kinematic law, 1 px noise: 0.53 -> 2.56 px RMS); the
    model image velocity only for a difference camera (a true-velocity sensor keeps it)."""
    on, tau = compensation(options)
    slow = sensor.frame_time > Tc * (1.0 + 1e-9)
    return Prediction(Tc, n_periods + 1, on, tau if slow else 0.0,
                      model_velocity=sensor.model.velocity == "difference",
                      bias=options.observer_bias)


def _peak_over_limit(plant, commands: np.ndarray) -> float | None:
    """max |command| / limit over the run and the joints with a finite limit (torque plants;
    ``None`` without finite limits). Above 1 the plant clipped it (``saturated`` flags it)."""
    lim = np.asarray(getattr(plant, "limits", ()), dtype=float)
    if plant.kind != "torque" or lim.size == 0 or not np.isfinite(lim).any() or not commands.size:
        return None
    fin = np.isfinite(lim) & (lim > 0)
    with np.errstate(invalid="ignore"):
        ratio = np.abs(commands[:, fin]) / lim[fin]
    ratio = ratio[np.isfinite(ratio)]
    return float(ratio.max()) if ratio.size else None


def _initial_state(robot, q0, dq0) -> tuple[np.ndarray, np.ndarray]:
    """``(q0 (nq,) [rad], dq0 (nv,) [rad/s])`` as fresh float arrays; ``q0`` may be one angle
    per DOF when nq != nv, ``dq0`` ``None`` (zero)."""
    nq, nv = robot.model.nq, robot.model.nv
    q0 = np.asarray(q0, dtype=float)
    if nq != nv and q0.shape == (nv,):
        q0 = robot.configuration(q0)
    q0 = as_vector(q0, "q0", nq).copy()
    dq0 = np.zeros(nv) if dq0 is None else as_vector(dq0, "dq0", nv).copy()
    return q0, dq0


def _plant(plant, robot, kind, mode, torque_limits, h) -> Plant:
    """The given ``plant`` after checks, or the Pinocchio plant of ``robot`` for ``kind``
    (an ideal velocity servo)."""
    if plant is None:
        return make_plant(robot, kind, torque_limits, 0.0, h)
    if not isinstance(plant, Plant):
        raise InputError(f"plant must be a visadapt.sim.Plant, got {type(plant).__name__}")
    if plant.kind != kind:
        raise InputError(f"plant kind {plant.kind!r} does not match the controller's "
                         f"command_kind {kind!r}")
    if torque_limits is not None:
        raise InputError("with a plant, leave torque_limits at None (the plant applies its own)")
    if mode == "continuous" and not isinstance(plant, SimulatedPlant):
        raise InputError("mode='continuous' needs a SimulatedPlant (a continuous-time model)")
    return plant


def _sensor_model(sensors, mode: str) -> SensorModel:
    """``sensors`` checked (``None``: the ideal sensor); realism needs the sampled mode."""
    sensor_model = sensors if sensors is not None else SensorModel()
    if not isinstance(sensor_model, SensorModel):
        raise InputError("sensors must be a SensorModel or None")
    if mode == "continuous" and not sensor_model.ideal:
        raise InputError("sensor realism (noise, quantisation, frame rate, latency, "
                         "difference velocity) needs mode='sampled'")
    return sensor_model
