"""Scenario runs on another plant and/or through a camera: ``visadapt run --plant --vision``.

* ``plant="mujoco"`` without vision: the simulator (:func:`visadapt.experiments.scenarios.base.run`)
  with :class:`~visadapt.sim.mujoco_plant.MujocoPlant` in place of the Pinocchio plant.
* ``vision="aruco"``: the scenario's law in a :class:`~visadapt.servo.ServoLoop` (its
  estimates, gains and trajectory), closed by :func:`~visadapt.servo.run_servo` around the
  plant, fed by :class:`visadapt.vision.MarkerCamera`: an ArUco marker on the end effector
  centred on the feature point, rendered with the TRUE camera every camera frame and
  detected by OpenCV; the loop gets the detected centre, late by the latency, and estimates
  the image velocity itself (:class:`~visadapt.servo.FrameTracker`).
"""

from __future__ import annotations

from ..errors import InputError
from ..laws import CONTROLLERS
from ..servo.loop import ServoLoop
from ..servo.run import run_servo
from ..sim import make_plant
from ..sim.imperfections import PlantImperfections
from ..sim.mujoco_plant import MujocoPlant
from ..vision import MarkerCamera
from .scenarios.base import record_scenario, run

__all__ = ["PLANTS", "VISION", "make_any_plant", "run_scenario"]

PLANTS = ("pinocchio", "mujoco")
VISION = (None, "aruco")


def make_any_plant(name: str, robot, kind: str, torque_limits=None,
                   integrator_step: float = 0.001, servo_time_constant: float = 0.0,
                   imperfections: PlantImperfections | None = None):
    """The plant called ``name`` ("pinocchio" or "mujoco") for command ``kind``, integrated at
    ``integrator_step`` [s] (``servo_time_constant`` [s]: the velocity servo's lag, or
    ``imperfections.servo_lag`` if that is set; the mechanical ``imperfections`` need MuJoCo)."""
    imp = imperfections or PlantImperfections()
    lag = imp.servo_lag or servo_time_constant
    if name == "pinocchio":
        if imp.mechanical:
            raise InputError("joint damping, armature, friction and inertia errors are options "
                             "of the MuJoCo plant: add --plant mujoco")
        return make_plant(robot, kind, torque_limits, lag, integrator_step)
    if name == "mujoco":
        return MujocoPlant(robot, kind, torque_limits, lag, integrator_step, imp)
    raise InputError(f"unknown plant {name!r}; valid: {', '.join(PLANTS)}")


def run_scenario(scenario, kind: str, *, plant: str = "pinocchio", vision: str | None = None,
                 camera_hz: float = 30.0, latency_frames: int = 1, noise_px: float = 0.0,
                 marker_side: float = 0.08, between_frames: str = "predict",
                 velocity_filter: float = 0.15, drop: float = 0.0, seed: int = 0,
                 progress: bool = False, imperfections: PlantImperfections | None = None):
    """Run ``scenario`` with law ``kind`` on ``plant``, through ``vision`` (module docstring).

    Args:
        camera_hz, latency_frames, noise_px: the camera (vision only): frame rate [Hz],
            latency [frames], Gaussian image noise added to the rendered frame [grey levels
            of 255].
        marker_side: the marker's side [m] (black square; a white margin of one cell).
        drop: fraction of frames with the marker hidden (vision only; lost frames).
        between_frames, velocity_filter: the loop's handling of the frames (see
            :class:`~visadapt.servo.FrameTracker`).
        imperfections: the plant's damping, armature, friction, inertia errors and servo
            lag (:class:`~visadapt.sim.imperfections.PlantImperfections`).

    Returns:
        :class:`~visadapt.sim.SimulationResult` (truth from the true projection);
        with vision its metadata holds the detector's measured accuracy (``"vision"``).
    """
    if vision not in VISION:
        raise InputError(f"unknown vision {vision!r}; valid: aruco (or none)")
    robot = scenario.robot

    if kind not in CONTROLLERS:
        raise InputError(f"unknown controller {kind!r}; valid: {', '.join(CONTROLLERS)}")
    cmd_kind = CONTROLLERS[kind].command_kind
    the_plant = make_any_plant(plant, robot, cmd_kind, scenario.torque_limits,
                               scenario.integrator_step, imperfections=imperfections)
    if vision is None:
        if plant == "pinocchio":
            lag = imperfections.servo_lag if imperfections is not None else 0.0
            return run(scenario, kind, progress=progress, servo_time_constant=lag)
        return run(scenario, kind, progress=progress, plant=the_plant)

    if robot.n_features != 1:
        raise InputError("vision runs track one marker: give the robot one feature point "
                         f"(it has {robot.n_features})")
    sensor = MarkerCamera(robot, scenario.camera, scenario.q0, side=marker_side, rate=camera_hz,
                          latency_frames=latency_frames, noise=noise_px, drop=drop, seed=seed)
    servo = ServoLoop.from_scenario(scenario, kind, between_frames=between_frames,
                                    velocity_filter=velocity_filter)
    res = run_servo(servo, the_plant, scenario.camera, scenario.duration, scenario.q0,
                    scenario.dq0, sensor=sensor)
    record_scenario(res, scenario)  # names, |Δx(0)| and x_d of the task (not of the blend)
    res.metadata.update(vision=sensor.accuracy())
    return res
