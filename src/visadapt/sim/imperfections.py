"""What a real arm has and its URDF model lacks, for the MuJoCo plant to test the laws against.

:class:`PlantImperfections` holds the options of ``visadapt run --plant mujoco`` (flags
``--plant-damping``, ``--plant-armature``, ``--plant-friction``, ``--plant-inertia-error``,
``--plant-seed``, ``--servo-lag``; scenario section ``[plant]``); :func:`apply_imperfections`
writes them into the twin's ``MjModel`` after it was compiled from the URDF:

* ``damping`` [N m s/rad]: viscous joint damping, ``tau_passive = -damping * dq`` on every joint;
* ``armature`` [kg m^2]: rotor inertia reflected through the gearbox, added to every diagonal
  entry of the joint-space mass matrix;
* ``friction`` [N m]: dry (Coulomb) joint friction, MuJoCo's ``frictionloss`` (a constraint
  force of at most ``friction`` opposing the motion; turns MuJoCo's constraint solver on, for
  these friction rows only: joint limits and contacts stay off);
* ``inertia_error`` (a fraction ``f`` in [0, 0.9]): every moving body's mass multiplied by
  ``1 + u_m`` and its rotational inertia about its centre of mass by ``1 + u_I``, ``u_m, u_I``
  drawn uniformly in ``[-f, f]`` from ``seed`` (independently per body). Both factors are
  positive, so each body's pseudo-inertia stays positive definite: the perturbed arm is a
  physically consistent arm, only not the URDF's;
* ``servo_lag`` [s]: the time constant T of the velocity plant's servo (a position-controlled
  arm executing velocity commands, :mod:`visadapt.sim.lagged_drive`: the command lagged by
  T, ``T ddq + dq = command`` on the arm's model; 0 = ideal servo).

The torque plant feels all four mechanical options. The velocity plant with ``servo_lag = 0``
is kinematic (``q += period * command``) and feels none of them; with a lag its drive's
computed torque uses the twin's own mass matrix (armature and perturbed inertias included)
and bias forces (damping and friction not included: they act on it as disturbances, as on a
real servo), and its integral action rejects them: a constant disturbance leaves no velocity
error, only a position error ``(K_p M)^-1 tau_d`` (docs/robust.md, "Plants the model
lacks").
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InputError

__all__ = ["PlantImperfections", "apply_imperfections", "inertia_factors"]

_MAX_INERTIA_ERROR = 0.9


@dataclass(frozen=True)
class PlantImperfections:
    """Joint damping [N m s/rad], armature [kg m^2], dry friction [N m] (each one value for
    every joint), relative inertia error (fraction), its seed, and the velocity servo's time
    constant [s] (module docstring). All zero: the URDF's rigid-body model exactly."""

    damping: float = 0.0
    armature: float = 0.0
    friction: float = 0.0
    inertia_error: float = 0.0
    seed: int = 0
    servo_lag: float = 0.0

    def __post_init__(self):
        for name in ("damping", "armature", "friction", "servo_lag"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"plant {name} must be a finite number >= 0, got {v!r}")
        f = self.inertia_error
        if not (isinstance(f, (int, float)) and math.isfinite(f) and 0 <= f <= _MAX_INERTIA_ERROR):
            raise InputError(f"plant inertia_error must be a fraction in [0, "
                             f"{_MAX_INERTIA_ERROR}] (masses and inertias stay positive), got {f!r}")
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise InputError(f"plant seed must be an integer >= 0, got {self.seed!r}")

    @property
    def mechanical(self) -> bool:
        """Whether any of damping, armature, friction, inertia error is set."""
        return bool(self.damping or self.armature or self.friction or self.inertia_error)

    def describe(self) -> dict:
        """JSON-ready values (for the run metadata)."""
        return asdict(self)


def inertia_factors(n_bodies: int, error: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``(mass factors, inertia factors)``, each (n_bodies,) in ``[1 - error, 1 + error]``
    (``error`` a fraction; the factors dimensionless), drawn uniformly from ``seed`` (the
    same seed gives the same arm)."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-error, error, size=(2, n_bodies))
    return 1.0 + u[0], 1.0 + u[1]


def apply_imperfections(m, imp: PlantImperfections, mujoco) -> None:
    """Write ``imp``'s mechanical options into the compiled ``MjModel`` ``m`` (in place;
    body 0, the world, is left alone)."""
    m.dof_damping[:] = imp.damping
    m.dof_armature[:] = imp.armature
    m.dof_frictionloss[:] = imp.friction
    if imp.friction > 0:  # frictionloss is a constraint row; limits and contacts stay off
        m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    if imp.inertia_error > 0:
        fm, fi = inertia_factors(m.nbody - 1, imp.inertia_error, imp.seed)
        m.body_mass[1:] *= fm
        m.body_inertia[1:] *= fi[:, None]
