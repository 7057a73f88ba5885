"""What a servo loop's law is built from: regressors, initial estimates, gains, the start.

:meth:`LawSetup.nominal` is the road for a real arm: generic unknowns (every entry of the
camera matrix, every URDF translation), estimates from the NOMINAL camera and the URDF's own
translations and inertias, gains scaled to the arm at the start state. :meth:`LawSetup.from_scenario`
takes a simulation scenario's choices instead (to reproduce a simulation exactly).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..adaptation.parameter_sets import Tolerances, kinematic_box
from ..errors import InputError, ShapeError
from ..laws import CONTROLLERS, Gains, Robustness
from ..laws.feature_rank import check_paper_law, needs_least_squares
from ..laws.tuning import blend_time, per_law_gains, scaled_gains, task_joint_speed
from ..regressors.dynamic import DynamicRegressor
from ..regressors.image import ImageRegressor
from ..regressors.unknowns import camera_generic, kinematics_generic
from ..runtime.options import LoopOptions
from ..runtime.trajectories import Blend, Constant, from_callable

__all__ = ["LawSetup", "command_limits"]

#: The typical image speed [px/s] assumed for a set-point (or slow) target: it scales the
#: gains and sets the robust blend's pace (a 40 px error is closed in about 2 s).
MIN_TYPICAL_SPEED = 20.0


def command_limits(model, kind: str, limits) -> np.ndarray:
    """Per-joint command limits (nv,): the URDF's effort [N m] (torque) or velocity [rad/s]
    limits for ``limits=None`` (``inf`` where not finite and positive), none for False, or
    the scalar / per-joint values given."""
    nv = model.nv
    if limits is False:
        return np.full(nv, np.inf)
    if limits is None:
        src = model.effortLimit if kind == "torque" else model.velocityLimit
        lim = np.array(src, dtype=float).copy()
        lim[~np.isfinite(lim) | (lim <= 0)] = np.inf
        return lim
    arr = np.asarray(limits, dtype=float)
    if arr.ndim == 0:
        arr = np.full(nv, float(arr))
    if arr.shape != (nv,):
        raise ShapeError("limits", (nv,), arr.shape)
    if np.isnan(arr).any() or (arr <= 0).any():
        raise InputError(f"command limits must be > 0 (inf: none), got {arr}")
    return arr.copy()


@dataclass(eq=False)
class LawSetup:
    """The law's ingredients (see the module docstring).

    Attributes:
        kind: the controller name ("inverse-jacobian", "transpose-jacobian", "kinematic").
        mode: "robust" or "paper".
        image: :class:`~visadapt.regressors.image.ImageRegressor`; dynamics:
            :class:`~visadapt.regressors.dynamic.DynamicRegressor`.
        a_z_hat, a_zperp_hat, a_d_hat: initial estimates.
        gains: :class:`~visadapt.laws.Gains`, or None: scaled at the start.
        robust: :class:`~visadapt.laws.Robustness` for robust mode, or None: the
            default with the normalised-gradient references of the scaled gains.
        loop: robust mode's loop options (:class:`~visadapt.runtime.options.LoopOptions`),
            or None: :meth:`LoopOptions.robust`; paper mode runs the paper's loop (all off).
        blend: robust mode: start the desired trajectory at the measured image and blend.
        typical_speed: typical image speed [px/s] (None: from the target, at least
            :data:`MIN_TYPICAL_SPEED`).
        options: further controller arguments (``posture_gain``, ``backend``, ``strict``...).
    """

    kind: str
    mode: str
    image: object
    dynamics: object
    a_z_hat: np.ndarray
    a_zperp_hat: np.ndarray
    a_d_hat: np.ndarray | None
    gains: Gains | None = None
    robust: Robustness | None = None
    loop: LoopOptions | None = None
    blend: bool = True
    typical_speed: float | None = None
    options: dict = field(default_factory=dict)

    @property
    def command_kind(self) -> str:
        """"torque" or "velocity"."""
        return CONTROLLERS[self.kind].command_kind

    @classmethod
    def nominal(cls, robot, camera, kind: str, mode: str = "robust", a_d_hat=None,
                tolerances: Tolerances | None = None, **options) -> LawSetup:
        """Generic unknowns, estimates from ``camera`` (the nominal guess) and the URDF.

        Args:
            a_d_hat: the dynamic estimate (default: the URDF's inertias, in the base
                parameters of Pinocchio's torque regressor).
            tolerances: robust mode: how far the true camera and arm may be from ``camera``
                and the URDF (:class:`~visadapt.adaptation.parameter_sets.Tolerances`, default
                ``Tolerances()``); the kinematic estimates are kept in the box they imply and
                the start is certified over them (at the start pose: the task's poses need a
                model of the target, which the servo loop does not have).
            options: further :class:`LawSetup` fields (``gains``, ``robust``, ``loop``,
                ``blend``, ``typical_speed``) or controller arguments.
        """
        _check_kind(kind, mode)
        image = ImageRegressor(robot, camera_generic(), kinematics_generic(robot))
        a_z, a_perp = image.coordinates(camera)
        dynamics = DynamicRegressor(robot.model)
        if a_d_hat is None:
            a_d_hat = dynamics.true_parameters(robot.model)
        fields_ = {k: options.pop(k) for k in ("gains", "robust", "loop", "blend", "typical_speed")
                   if k in options}
        if mode == "robust":
            options.setdefault("parameter_set", kinematic_box(image, camera, None, tolerances))
        return cls(kind, mode, image, dynamics, a_z, a_perp, np.asarray(a_d_hat, float),
                   options=options, **fields_)

    @classmethod
    def from_scenario(cls, scenario, kind: str) -> LawSetup:
        """A scenario's regressors, initial estimates, gains, robust options and loop; its
        trajectory is already blended (``blend=False``)."""
        _check_kind(kind, scenario.mode)
        bounded = scenario.mode == "robust" and scenario.parameter_set is not None
        return cls(kind, scenario.mode, scenario.image, scenario.dynamics, scenario.a_z_hat0,
                   scenario.a_zperp_hat0, scenario.a_d_hat0, gains=scenario.gains_for(kind),
                   robust=scenario.robust, loop=scenario.loop, blend=False,
                   options={"parameter_set": scenario.parameter_set} if bounded else {})

    def check(self, robot, kind: str, mode: str) -> None:
        """The setup is for ``robot``, law ``kind`` and ``mode``."""
        _check_kind(kind, mode)
        if (kind, mode) != (self.kind, self.mode):
            raise InputError(f"setup is for {self.kind!r} in {self.mode!r} mode, not {kind!r} "
                             f"in {mode!r}")
        if self.image.robot.model.nv != robot.nv or self.image.N != robot.n_features:
            raise InputError("setup's image regressor is for another robot or feature set")

    @staticmethod
    def target(spec, size: int):
        """A trajectory from a target spec: a :class:`~visadapt.runtime.trajectories.Trajectory`,
        a function ``t -> (x_d, dx_d, ddx_d)`` or ``t -> x_d`` (wrapped by
        :func:`~visadapt.runtime.trajectories.from_callable`), or a set-point image (2N,) / (N, 2)
        [px] (a :class:`~visadapt.runtime.trajectories.Constant`)."""
        if callable(spec):
            traj = spec if hasattr(spec, "size") else from_callable(spec)
            if traj.size != size:
                raise ShapeError("target trajectory", (size,), (traj.size,))
            return traj
        c = Constant(spec)
        if c.size != size:
            raise ShapeError("target (set-point image)", (size,), (c.size,))
        return c

    def speed(self, target, horizon: float = 20.0) -> float:
        """Typical image speed [px/s]: given, or the target's peak over ``horizon`` [s]."""
        if self.typical_speed is not None:
            return float(self.typical_speed)
        v = max(float(np.abs(np.asarray(target(t)[1], float)).max())
                for t in np.linspace(0.0, horizon, 201))
        return max(v, MIN_TYPICAL_SPEED)

    def build(self, kind: str, q, x, target, control_period: float):
        """``(controller, trajectory, loop options)`` for a start at configuration ``q`` with measured image
        ``x`` [px]: gains scaled there unless given (Gamma_d bounded per joint at a target's
        ``joint_speed``), the robust blend from ``x``; robust options not given: the
        least-squares reference where 2N exceeds the rank J*^ can have
        (:func:`~visadapt.laws.feature_rank.needs_least_squares`).

        Raises:
            SingularGramMatrix: paper mode on points eq. 22 cannot run."""
        robot = self.image.robot
        check_paper_law(robot, self.mode)  # SingularGramMatrix before the loop runs
        robust = self.mode == "robust"
        v_typ = self.speed(target) if (self.gains is None or (robust and self.blend)) else 0.0
        gains, rb = self.gains, self.robust
        if gains is None:
            scaled, norms = scaled_gains(robot, self.image, self.dynamics, q, x,
                                         self.a_z_hat, self.a_zperp_hat, v_typ,
                                         control_period=control_period, return_norms=True,
                                         task_joint_speed=task_joint_speed(target))
            normalised = robust and (rb is None or rb.normalised_transpose)
            gains = per_law_gains(scaled, normalised).get(kind, scaled)
            if rb is None:
                rb = Robustness(y_ref_z=norms[0], y_ref_perp=norms[1],
                                least_squares=needs_least_squares(robot))
        trajectory = target
        if robust and self.blend:
            trajectory = Blend(x, target, duration=blend_time(x, target, v_typ))
        cls = CONTROLLERS[kind]
        if robust and rb is None:
            rb = Robustness(least_squares=needs_least_squares(robot))
        kw = dict(gains=gains, a_z_hat=self.a_z_hat, a_zperp_hat=self.a_zperp_hat,
                  robust=rb if robust else None, **self.options)
        if cls.uses_dynamics:
            kw.update(dynamics=self.dynamics, a_d_hat=self.a_d_hat)
        loop = (self.loop or LoopOptions.robust()) if robust else LoopOptions()
        return cls(self.image, **kw), trajectory, loop


def _check_kind(kind: str, mode: str) -> None:
    if kind not in CONTROLLERS:
        raise InputError(f"unknown controller {kind!r}; valid: {', '.join(CONTROLLERS)}")
    if mode not in ("paper", "robust"):
        raise InputError(f"unknown mode {mode!r}; valid: paper, robust")
