"""Scenario runs on another plant and/or through a camera: ``visadapt run --plant --vision``.

* ``plant="mujoco"`` without vision: the simulator (:func:`visadapt.experiments.scenarios.base.run`)
  with :class:`~visadapt.sim.mujoco_plant.MujocoPlant` in place of the Pinocchio plant.
* ``vision="aruco"`` or ``"apriltag"`` (or :class:`~visadapt.vision.VisionSettings`): the
  scenario's law in a :class:`~visadapt.servo.ServoLoop` (its estimates, gains and
  trajectory), closed by :func:`~visadapt.servo.run_servo` around the plant, fed by
  :class:`visadapt.vision.MarkerCamera`: a marker on the end effector, rendered with the TRUE
  camera every camera frame (the tag alone, or the MuJoCo scene with the arm) and detected by
  OpenCV; the loop gets the detected centre or corners, late by the latency, and estimates
  the image velocity itself (:class:`~visadapt.servo.FrameTracker`). A frame without the
  marker is missing (NaN): the loop's prediction carries it and adaptation waits.
* :func:`marker_scenario`: the scenario whose feature points are the marker's corners
  (``features="marker"``) or its centre moved off the feature point (a standoff).
"""

from __future__ import annotations

from dataclasses import replace

from ..errors import InputError
from ..laws import CONTROLLERS
from ..servo.build import LawSetup
from ..servo.loop import ServoLoop
from ..servo.run import run_servo
from ..sim import make_plant
from ..sim.imperfections import PlantImperfections
from ..sim.mujoco_plant import MujocoPlant
from ..vision import MarkerCamera, VisionSettings
from .scenarios.base import record_scenario, run

__all__ = ["PLANTS", "VISION", "make_any_plant", "law_setup", "run_scenario", "marker_scenario",
           "vision_settings"]

PLANTS = ("pinocchio", "mujoco")
VISION = (None, "aruco", "apriltag")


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


def vision_settings(vision, **camera) -> VisionSettings | None:
    """The :class:`~visadapt.vision.VisionSettings` of ``vision`` (None, a detector name
    "aruco" / "apriltag", or settings) with the keyword overrides ``camera`` (its fields)."""
    if vision is None:
        return None
    if isinstance(vision, VisionSettings):
        return replace(vision, **camera) if camera else vision
    if vision not in VISION[1:]:
        raise InputError(f"unknown vision {vision!r}; valid: {', '.join(VISION[1:])} (or none)")
    return VisionSettings(detector=vision, **camera)


def marker_scenario(scenario, settings: VisionSettings, rebuild=None):
    """``(scenario, marker)``: the marker mounted on ``scenario``'s arm (its first feature
    point, facing the camera at q0) and the scenario whose feature points are what
    ``settings`` measures (rebuilt by ``rebuild(robot)`` -> Scenario, default
    :func:`~visadapt.experiments.scenarios.generic.arm_scenario` with the scenario's camera,
    start, duration, mode and rates, when the feature points change)."""
    from .scenarios.generic import arm_scenario

    marker = settings.marker_for(scenario.robot, scenario.camera, scenario.q0)
    if not settings.changes_features():
        return scenario, marker
    robot = settings.robot_for(scenario.robot, marker)
    if rebuild is None:
        def rebuild(r):
            return arm_scenario(r, camera=scenario.camera, q0=scenario.q0,
                                duration=scenario.duration, mode=scenario.mode,
                                control_period=scenario.control_period,
                                integrator_step=scenario.integrator_step)
    return rebuild(robot), marker


def law_setup(scenario, kind: str) -> LawSetup:
    """The servo loop's :class:`~visadapt.servo.build.LawSetup` of ``scenario`` for law
    ``kind``, with the kinematic law's declared servo lead (``scenario.servo_time_constant``)
    among its controller arguments."""
    setup = LawSetup.from_scenario(scenario, kind)
    if CONTROLLERS[kind].command_kind == "velocity" and scenario.servo_time_constant > 0:
        setup = replace(setup, options={**setup.options,
                                        "servo_time_constant": scenario.servo_time_constant})
    return setup


def run_scenario(scenario, kind: str, *, plant: str = "pinocchio", vision=None,
                 between_frames: str = "predict", velocity_filter: float = 0.15,
                 progress: bool = False, marker=None, on_frame=None,
                 imperfections: PlantImperfections | None = None, sensors=None, **camera):
    """Run ``scenario`` with law ``kind`` on ``plant``, through ``vision`` (module docstring).

    Args:
        vision: None (the plain simulator), "aruco", "apriltag" or
            :class:`~visadapt.vision.VisionSettings`; ``camera``: overrides of its fields
            (``camera_hz`` [Hz], ``latency_frames``, ``noise`` [grey levels], ``marker_side``
            [m], ``render`` "tag" / "robot", ``features`` "centre" / "marker", ``drop``,
            ``seed``, ...).
        marker: the :class:`~visadapt.vision.Marker` (default: mounted facing the camera at
            q0 on the feature point; with ``features="marker"`` the scenario's feature points
            must be its corners: see :func:`marker_scenario`).
        on_frame: called with every rendered frame (a video writer).
        between_frames, velocity_filter: the loop's handling of the frames (see
            :class:`~visadapt.servo.FrameTracker`).
        imperfections: the plant's damping, armature, friction, inertia errors and servo
            lag (:class:`~visadapt.sim.imperfections.PlantImperfections`).
        sensors: without ``vision``, the simulated camera's
            :class:`~visadapt.sim.SensorModel` (noise, rate, latency, lost frames; None: an
            ideal camera); with ``vision`` the detector is the measurement (an
            :class:`~visadapt.errors.InputError`).

    Returns:
        :class:`~visadapt.sim.SimulationResult` (truth from the true projection);
        with vision its metadata holds the detector's measured accuracy (``"vision"``) and
        the camera's per-frame records (``vision_frames``, not saved in summary.json).
    """
    settings = vision_settings(vision, **camera)
    robot = scenario.robot

    if kind not in CONTROLLERS:
        raise InputError(f"unknown controller {kind!r}; valid: {', '.join(CONTROLLERS)}")
    cmd_kind = CONTROLLERS[kind].command_kind
    if settings is not None and settings.render == "robot":
        from ..vision.scene import prepare_gl

        prepare_gl()  # before the MuJoCo plant imports mujoco
    the_plant = make_any_plant(plant, robot, cmd_kind, scenario.torque_limits,
                               scenario.integrator_step, imperfections=imperfections)
    if settings is None:  # the plant holds the scenario's torque limits and the servo lag
        return run(scenario, kind, progress=progress, plant=the_plant, torque_limits=None,
                   sensors=sensors)
    if sensors is not None:
        raise InputError("with vision the measurement is the detector's: no SensorModel "
                         "(its noise, rate and latency are the vision settings')")

    n_points = 4 if settings.features == "marker" else 1
    if robot.n_features != n_points:
        what = "4 corners: four feature points" if n_points == 4 else "centre: one feature point"
        raise InputError(f"vision runs with features={settings.features!r} track the marker's "
                         f"{what}; the robot has {robot.n_features} (build the scenario with "
                         "marker_scenario)")
    if marker is None:
        if settings.changes_features():
            raise InputError("this vision setting moves the feature points: build the scenario "
                             "with marker_scenario(scenario, settings) and pass its marker")
        marker = settings.marker_for(robot, scenario.camera, scenario.q0)
    sensor = MarkerCamera(robot, scenario.camera, marker, rate=settings.camera_hz,
                          latency_frames=settings.latency_frames, noise=settings.noise,
                          drop=settings.drop, seed=settings.seed, refine=settings.refine,
                          render=settings.render, features=settings.features,
                          scene=settings.scene(), on_frame=on_frame)
    servo = ServoLoop.from_scenario(scenario, kind, setup=law_setup(scenario, kind),
                                    between_frames=between_frames, velocity_filter=velocity_filter)
    try:
        res = run_servo(servo, the_plant, scenario.camera, scenario.duration, scenario.q0,
                        scenario.dq0, sensor=sensor)
    finally:
        sensor.close()
    record_scenario(res, scenario)  # names, |Δx(0)| and x_d of the task (not of the blend)
    res.metadata.update(vision=sensor.accuracy(), vision_settings=settings.to_dict())
    res.vision_frames = sensor.frames()
    return res
