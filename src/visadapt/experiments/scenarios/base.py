"""A scenario: the true system, what the controller believes, gains, initial state, task."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ...camera.pinhole import PinholeCamera
from ...errors import InputError, InvalidGain
from ...laws import CONTROLLERS, Controller, Gains, Robustness
from ...laws.feature_rank import check_paper_law
from ...laws.kinematic import check_servo_time_constant
from ...model.robot import RobotModel
from ...regressors.image import ImageRegressor
from ...runtime.options import LoopOptions
from ...sim import simulate
from ...sim.plant import VelocityPlant


@dataclass(frozen=True, eq=False)
class Scenario:
    """Everything a run needs.

    Attributes:
        name: short name ("paper_3dof", "panda", ...).
        robot: the true arm (its Pinocchio model is the plant).
        camera: the true camera.
        image: image regressor (declares the unknown camera/kinematic structure).
        dynamics: dynamic regressor (coordinates of a_d).
        a_z, a_zperp, a_d: true parameters in those coordinates (for reporting only).
        a_z_hat0, a_zperp_hat0, a_d_hat0: initial estimates.
        camera_estimated: the camera the initial estimates describe (for display).
        gains: default gains; per-controller overrides in ``gains_by_controller``.
        trajectory: desired image trajectory ``t -> (x_d, dx_d, ddx_d)``.
        q0, dq0: initial joint configuration (nq,) and velocity (nv,).
        duration, control_period, integrator_step: [s].
        mode: "paper" (published laws) or "robust" (:class:`Robustness` on).
        robust: the law's robust-mode options (used when mode == "robust").
        loop: the loop's robust-mode options (:class:`~visadapt.runtime.options.LoopOptions`,
            used when mode == "robust"; paper mode runs the paper's loop, all off).
        torque_limits: the plant's effort limits as :func:`visadapt.sim.simulate` takes them
            (None: the URDF's where finite).
        parameter_set: robust mode's box on the kinematic estimates, from the declared
            tolerances, with the task's poses of the start certificate
            (:class:`~visadapt.adaptation.parameter_sets.KinematicBox`; None: none).
        servo_time_constant: the velocity servo's declared time constant T [s] the kinematic
            law's command leads (robust mode; 0: an ideal servo, eq. 39 exactly;
            :mod:`visadapt.laws.kinematic`). Checked here: :class:`~visadapt.errors.InvalidGain`
            (not a number >= 0, or T > 0 in paper mode), :class:`~visadapt.errors.InvalidTiming`
            (0 < T < control_period).
    """

    name: str
    robot: RobotModel
    camera: PinholeCamera
    image: ImageRegressor
    dynamics: object
    a_z: np.ndarray
    a_zperp: np.ndarray
    a_d: np.ndarray
    a_z_hat0: np.ndarray
    a_zperp_hat0: np.ndarray
    a_d_hat0: np.ndarray
    trajectory: object
    q0: np.ndarray
    dq0: np.ndarray
    gains: Gains = field(default_factory=Gains.paper)
    gains_by_controller: dict = field(default_factory=dict)
    camera_estimated: PinholeCamera | None = None
    duration: float = 30.0
    control_period: float = 0.005
    integrator_step: float = 0.001
    mode: str = "paper"
    robust: Robustness = field(default_factory=Robustness)
    loop: LoopOptions = field(default_factory=LoopOptions.robust)
    torque_limits: np.ndarray | None = None
    parameter_set: object = None
    servo_time_constant: float = 0.0

    def __post_init__(self):
        T = check_servo_time_constant(self.servo_time_constant, self.control_period)
        if T > 0.0 and self.mode == "paper":
            raise InvalidGain("servo_time_constant", "the servo lead is a robust-mode measure "
                              "(paper mode runs eq. 39 exactly): use robust mode or declare 0")
        object.__setattr__(self, "servo_time_constant", T)

    def with_(self, **changes) -> Scenario:
        """Copy with some fields changed."""
        return replace(self, **changes)

    def gains_for(self, controller: str) -> Gains:
        """The gains of ``controller`` ("inverse-jacobian", ...): its own entry of
        ``gains_by_controller`` if any, else the shared ``gains``."""
        return self.gains_by_controller.get(controller, self.gains)

    @property
    def loop_options(self) -> LoopOptions:
        """The loop this scenario runs in: ``loop`` in robust mode (latency compensation,
        observer, torque stop, governor), the paper's loop (all off) in paper mode."""
        return self.loop if self.mode == "robust" else LoopOptions()

    def controller(self, kind: str, **kwargs) -> Controller:
        """A fresh controller of ``kind`` ("inverse-jacobian", "transpose-jacobian",
        "kinematic") with this scenario's gains, initial estimates and mode (robust mode:
        ``robust``, with its least-squares reference where the scenario set it).

        Raises:
            SingularGramMatrix: paper mode on feature points whose J*^ cannot have the rank
                eq. 22 needs (:func:`visadapt.laws.feature_rank.check_paper_law`)."""
        if kind not in CONTROLLERS:
            raise InputError(f"unknown controller '{kind}'; valid: {', '.join(CONTROLLERS)}")
        if self.mode not in ("paper", "robust"):
            raise InputError(f"unknown mode '{self.mode}'; valid: paper, robust")

        check_paper_law(self.robot, self.mode)  # SingularGramMatrix: before anything runs
        cls = CONTROLLERS[kind]
        if cls.uses_dynamics:  # a torque law needs usable inertia (NoUsableInertia otherwise)
            self.robot.require_inertia()
        kw = dict(
            gains=self.gains_for(kind),
            a_z_hat=self.a_z_hat0,
            a_zperp_hat=self.a_zperp_hat0,
            robust=self.robust if self.mode == "robust" else None,
        )
        if cls.uses_dynamics:
            kw.update(dynamics=self.dynamics, a_d_hat=self.a_d_hat0)
        elif self.servo_time_constant > 0.0:  # the kinematic law's servo lead
            kw.update(servo_time_constant=self.servo_time_constant)
        kw.update(kwargs)
        if kw["robust"] is not None and self.parameter_set is not None:
            kw.setdefault("parameter_set", self.parameter_set)
        return cls(self.image, **kw)


def run(scenario: Scenario, controller: str, timing: str = "sampled", progress: bool = False,
        controller_options: dict | None = None, wrap=None, servo_lag: float = 0.0,
        **simulate_kwargs):
    """Simulate ``scenario`` with a fresh ``controller`` ("inverse-jacobian", ...).

    Args:
        timing: "sampled" (the paper's 5 ms zero-order-hold controller, RK4 plant) or
            "continuous" (controller at every RK4 stage).
        controller_options: extra controller arguments (e.g. ``strict=True,
            rank_threshold=...``).
        wrap: ``controller -> controller`` applied before simulating (e.g. the CLI's
            :meth:`visadapt.cli.interrupts.SignalGuard.wrap`).
        servo_lag: a velocity law's joint servo lag T [s] (a
            :class:`~visadapt.sim.plant.VelocityPlant`; 0: ideal); a torque law ignores it.
        simulate_kwargs: passed to :func:`visadapt.sim.simulate` (e.g. ``sensors``,
            ``duration``).

    Returns:
        :class:`visadapt.sim.SimulationResult` (status "aborted: ..." if it diverged).
    """
    kw = dict(duration=scenario.duration, control_period=scenario.control_period,
              integrator_step=scenario.integrator_step, mode=timing, progress=progress,
              torque_limits=scenario.torque_limits, loop=scenario.loop_options)
    kw.update(simulate_kwargs)
    ctrl = scenario.controller(controller, **(controller_options or {}))
    if wrap is not None:
        ctrl = wrap(ctrl)
    if servo_lag > 0 and getattr(ctrl, "command_kind", None) == "velocity":
        kw.setdefault("plant", VelocityPlant(scenario.robot, servo_lag, scenario.integrator_step))
    result = simulate(scenario.robot, scenario.camera, ctrl, scenario.trajectory, scenario.q0,
                      scenario.dq0, **kw)
    if getattr(ctrl, "servo_time_constant", 0.0):  # the kinematic law's declared servo lead
        result.metadata["servo_lead_s"] = ctrl.servo_time_constant
    record_scenario(result, scenario)
    return result


def record_scenario(result, scenario: Scenario) -> None:
    """Record the scenario and its task in ``result`` (any run of ``scenario``: simulated, on
    another plant or through a camera): the metadata's ``scenario``, ``law_mode``, parameter
    names and ``task_initial_error_px`` = |x(q0) − x_d,task(0)| [px] of the true projection,
    and ``x_d_task`` (T, 2N) [px], the task's desired trajectory at the recorded instants,
    when robust mode blended the reference in from x(0)."""
    target = getattr(scenario.trajectory, "target", scenario.trajectory)  # behind a Blend
    x0 = scenario.camera.project(scenario.robot.feature_positions(scenario.q0), check=False).ravel()
    result.metadata.update(scenario=scenario.name, law_mode=scenario.mode,
                           task_initial_error_px=float(np.linalg.norm(x0 - target(0.0)[0])),
                           names_z=list(scenario.image.names_z),
                           names_perp=list(scenario.image.names_perp),
                           names_d=list(getattr(scenario.dynamics, "names", ())))
    if target is not scenario.trajectory:
        blend = scenario.trajectory  # equal to the target from its end on (Blend)
        end = getattr(blend, "t0", 0.0) + getattr(blend, "duration", math.inf)
        task = np.array(result.x_d, dtype=float)
        for k in np.flatnonzero(~(np.asarray(result.t) >= end)):
            task[k] = target(float(result.t[k]))[0]
        result.x_d_task = task


def true_values(scenario: Scenario) -> dict:
    """True parameters in the controller's coordinates (for plots and reports)."""
    return {"a_z": scenario.a_z, "a_zperp": scenario.a_zperp, "a_d": scenario.a_d}
