"""MuJoCo as the plant: the same URDF as a rigid-body twin, behind :class:`Plant`.

Optional (``pip install -e '.[mujoco]'`` in the clone, MuJoCo 4): :mod:`mujoco` is imported only when a
:class:`MujocoPlant` is built. The URDF the robot was loaded from is compiled by MuJoCo's own
URDF importer after these edits, so that the twin has exactly the rigid-body model Pinocchio
has:

* ``<visual>`` and ``<collision>`` removed (no meshes to find, no contacts);
* ``<dynamics>`` removed (Pinocchio's dynamics ignore joint damping and friction);
* the joints the robot model locks become ``fixed`` (at their locked value, which must be 0);
* ``<compiler inertiafromgeom="false" balanceinertia="false" discardvisual="true"
  fusestatic="false">`` so MuJoCo keeps the URDF's inertias as they are;
* joint limits and all constraints off, gravity = the Pinocchio model's, RK4 at the
  integrator step (the Pinocchio plant's integrator).

Joints are matched by name; a continuous joint is one MuJoCo hinge angle and Pinocchio's
``(cos, sin)`` pair. Torques are applied as generalised forces (``qfrc_applied``). The
velocity plant is a joint velocity servo, ideal (``q += period * command``) or with a time
constant T: a position-controlled arm's drive (:mod:`visadapt.sim.lagged_drive`), the
command lagged by T into a reference velocity, integrated into a position reference and
tracked by a computed-torque PD position loop, ``tau = M (dv_ref/dt + K_v (v_ref - dq) +
K_p (q_ref - q)) + bias``, computed at the start of every MuJoCo step and held over it. On
the twin's own rigid-body model the arm's velocity is the lag ``T ddq + dq = command`` of
:class:`~visadapt.sim.plant.VelocityPlant`; what the model lacks (damping, friction) the
loop's integral action rejects.

``imperfections`` (:class:`~visadapt.sim.imperfections.PlantImperfections`) then adds what
a real arm has and the model lacks: joint damping, armature, dry friction, seeded inertia
errors (their servo lag is this plant's ``servo_time_constant``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from ..errors import InputError, InvalidTiming
from .imperfections import PlantImperfections, apply_imperfections
from .lagged_drive import LaggedDrive
from .plant import Plant, _limits

__all__ = ["MujocoPlant", "mujoco_model"]

_COMPILER = dict(inertiafromgeom="false", balanceinertia="false", discardvisual="true",
                 fusestatic="false", angle="radian")


def _import_mujoco():
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InputError("the MuJoCo plant needs the 'mujoco' package: pip install -e "
                         "'.[mujoco]' in the clone (or bash scripts/install.sh --dev)") from exc
    return mujoco


def twin_urdf(robot) -> str:
    """The robot's URDF text edited for MuJoCo (module docstring)."""
    if robot.urdf_path is None:
        raise InputError("the MuJoCo plant needs the robot's URDF (robot.urdf_path is None)")
    root = ET.parse(robot.urdf_path).getroot()
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                link.remove(el)
    locked = set(robot.locked_joints)
    full_names = [j.get("name") for j in root.iter("joint")]
    for joint in root.iter("joint"):
        for el in joint.findall("dynamics"):
            joint.remove(el)
        if joint.get("name") in locked:
            _check_locked_at_zero(robot, joint.get("name"), full_names)
            joint.set("type", "fixed")
    for el in root.findall("mujoco"):
        root.remove(el)
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(mj, "compiler", _COMPILER)
    return ET.tostring(root, encoding="unicode")


def _check_locked_at_zero(robot, name, full_names) -> None:
    import pinocchio as pin

    full = pin.buildModelFromUrdf(robot.urdf_path)
    j = full.getJointId(name)
    jm = full.joints[j]
    value = np.asarray(robot.q_locked)[jm.idx_q:jm.idx_q + jm.nq]
    neutral = pin.neutral(full)[jm.idx_q:jm.idx_q + jm.nq]
    if not np.allclose(value, neutral):
        raise InputError(f"the MuJoCo plant locks joint '{name}' at its zero position; the "
                         f"robot locks it at {value.tolist()}")


def mujoco_model(robot, integrator_step: float = 0.001):
    """The MuJoCo twin ``MjModel`` of ``robot`` (limits and constraints off, RK4 at
    ``integrator_step`` [s])."""
    mujoco = _import_mujoco()
    try:
        m = mujoco.MjModel.from_xml_string(twin_urdf(robot))
    except ValueError as exc:
        raise InputError(f"MuJoCo rejected the URDF of '{robot.name}': {exc}") from exc
    m.opt.timestep = float(integrator_step)
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    m.opt.gravity[:] = np.asarray(robot.model.gravity.linear)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    m.jnt_limited[:] = 0
    m.dof_damping[:] = 0.0
    m.dof_frictionloss[:] = 0.0
    m.dof_armature[:] = 0.0
    return m


class _JointIndex:
    """Pinocchio q/v <-> MuJoCo qpos/qvel, matched by joint name."""

    def __init__(self, robot, m, mujoco):
        model = robot.model
        self.nq, self.nv = model.nq, model.nv
        pin_v, mj_q, mj_v, cont_q, cont_mjq, plain_q, plain_mjq = [], [], [], [], [], [], []
        for j in range(1, model.njoints):
            name = model.names[j]
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise InputError(f"joint '{name}' of the robot model is not in the MuJoCo twin")
            jm = model.joints[j]
            qa, va = int(m.jnt_qposadr[jid]), int(m.jnt_dofadr[jid])
            pin_v.append(jm.idx_v)
            mj_v.append(va)
            mj_q.append(qa)
            if jm.nq == 2:
                cont_q.append(jm.idx_q)
                cont_mjq.append(qa)
            else:
                plain_q.append(jm.idx_q)
                plain_mjq.append(qa)
        if m.nv != model.nv:
            raise InputError(f"the MuJoCo twin has {m.nv} DOF, the robot model {model.nv}")
        self.pin_v, self.mj_v = np.array(pin_v), np.array(mj_v)
        # the common case: same order, no continuous joint (plain copies, no fancy indexing)
        self.identity = (not cont_q and plain_q == list(range(model.nq)) and plain_mjq == plain_q
                         and m.nq == model.nq and mj_v == pin_v == list(range(model.nv)))
        self.cont_q, self.cont_mjq = np.array(cont_q, int), np.array(cont_mjq, int)
        self.plain_q, self.plain_mjq = np.array(plain_q, int), np.array(plain_mjq, int)

    def to_mujoco(self, q, dq, qpos, qvel) -> None:
        qpos[self.plain_mjq] = q[self.plain_q]
        qpos[self.cont_mjq] = np.arctan2(q[self.cont_q + 1], q[self.cont_q])
        qvel[self.mj_v] = dq[self.pin_v]

    def from_mujoco(self, qpos, qvel) -> tuple[np.ndarray, np.ndarray]:
        if self.identity:
            return qpos.copy(), qvel.copy()
        q, dq = np.empty(self.nq), np.empty(self.nv)
        q[self.plain_q] = qpos[self.plain_mjq]
        th = qpos[self.cont_mjq]
        q[self.cont_q], q[self.cont_q + 1] = np.cos(th), np.sin(th)
        dq[self.pin_v] = qvel[self.mj_v]
        return q, dq

    def forces(self, tau, out) -> None:
        if self.identity:
            out[:] = tau
        else:
            out[self.mj_v] = tau[self.pin_v]


class MujocoPlant(Plant):
    """The arm simulated by MuJoCo (module docstring).

    Args:
        robot: the true robot (its URDF is loaded; ``robot.model`` gives nq, nv, names).
        kind: "torque" (commands in N m) or "velocity" (commands in rad/s).
        torque_limits: torque plant: ``None``: the URDF's effort limits; ``False``: none; a
            scalar or one value per joint [N m].
        servo_time_constant: velocity plant: T [s] (0: ideal servo; > 0: the lagging drive
            :attr:`drive`, whose reference velocity and position error are plant state).
        integrator_step: MuJoCo's RK4 step [s]; control periods must be multiples of it.
        imperfections: damping, armature, friction, inertia errors of the twin
            (:class:`~visadapt.sim.imperfections.PlantImperfections`; None: none).
    """

    def __init__(self, robot, kind: str = "torque", torque_limits=None,
                 servo_time_constant: float = 0.0, integrator_step: float = 0.001,
                 imperfections: PlantImperfections | None = None):
        if kind not in ("torque", "velocity"):
            raise InputError(f"plant kind must be 'torque' or 'velocity', got {kind!r}")
        T = float(servo_time_constant)
        if not (np.isfinite(T) and T >= 0):
            raise InputError(f"servo time constant must be >= 0, got {servo_time_constant!r}")
        self.mujoco = _import_mujoco()
        self.robot, self.model, self.kind = robot, robot.model, kind
        self.step = float(integrator_step)
        if not (np.isfinite(self.step) and self.step > 0):
            raise InvalidTiming(f"integrator_step must be > 0 s, got {integrator_step!r}")
        if T > 0 and self.step > T:
            raise InvalidTiming(f"integrator_step {self.step} s must not exceed the servo time "
                                f"constant {T} s")
        self.time_constant = T
        self.mj_model = mujoco_model(robot, self.step)
        self.imperfections = imperfections or PlantImperfections()
        apply_imperfections(self.mj_model, self.imperfections, self.mujoco)
        self.mj_data = self.mujoco.MjData(self.mj_model)
        self.mujoco.mj_setConst(self.mj_model, self.mj_data)
        d = self.mj_data  # its arrays, read once (each attribute access builds a new view)
        self._qpos, self._qvel, self._qfrc, self._bias = d.qpos, d.qvel, d.qfrc_applied, d.qfrc_bias
        self.index = _JointIndex(robot, self.mj_model, self.mujoco)
        if kind == "torque":
            self.limits = _limits(self.model, torque_limits)
        else:
            self.limits = np.full(self.model.nv, np.inf)
        self.saturates = bool(np.any(np.isfinite(self.limits)))
        self._neg_limits = -self.limits
        self._held = np.zeros(self.model.nv)
        self._period, self._n = None, 0  # the latest period [s] and its integrator steps
        self._M = np.zeros((self.model.nv, self.model.nv))
        nv = self.mj_model.nv
        #: the lagging velocity servo's drive (MuJoCo's joint order), None for the ideal servo
        self.drive = LaggedDrive(nv, T, self.step) if kind == "velocity" and T > 0 else None
        self._before, self._moved, self._drive_command = np.zeros(self.mj_model.nq), np.zeros(nv), np.zeros(nv)

    def reset(self, q, dq) -> None:
        """Place the twin at ``q`` (nq,) [rad], ``dq`` (nv,) [rad/s]; a lagging servo's drive in
        steady state at ``dq`` (:meth:`LaggedDrive.reset <visadapt.sim.lagged_drive.LaggedDrive.reset>`)."""
        d = self.mj_data
        self.mujoco.mj_resetData(self.mj_model, d)
        self.index.to_mujoco(np.asarray(q, float), np.asarray(dq, float), d.qpos, d.qvel)
        self.mujoco.mj_forward(self.mj_model, d)
        self.q, self.dq = self.index.from_mujoco(d.qpos, d.qvel)
        if self.drive is not None:
            self.drive.reset(d.qvel)

    def servo_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The lagging servo's ``(reference velocity v_ref [rad/s], position error q_ref - q
        [rad])``, (nv,) each in the Pinocchio model's joint order (copies)."""
        if self.drive is None:
            raise InputError("only a velocity plant with a servo time constant > 0 has a drive state")
        out = np.empty((2, self.model.nv))
        out[:, self.index.pin_v] = np.stack([self.drive.v_ref, self.drive.position_error])[:, self.index.mj_v]
        return out[0], out[1]

    def hold(self, command):
        """Hold the (saturated) torque [N m] or the velocity command [rad/s]; return it."""
        cmd = np.asarray(command, dtype=float)
        if self.kind == "torque" and self.saturates:  # (a new array)
            self._held = np.minimum(np.maximum(cmd, self._neg_limits), self.limits)
        else:
            self._held = cmd.copy()
        return self._held

    def substeps(self, period: float) -> int:
        """Integrator steps per control period ``period`` [s] (an integer, as :meth:`SimulatedPlant.substeps`)."""
        n = int(round(period / self.step))
        if n < 1 or abs(period / self.step - n) > 1e-9 * max(1.0, n):
            raise InvalidTiming(f"period {period} s must be an integer multiple of the MuJoCo "
                                f"step {self.step} s")
        return n

    def advance(self, period: float) -> None:
        """Let ``period`` [s] pass: MuJoCo steps (RK4) under the held command."""
        mujoco, m, d, idx = self.mujoco, self.mj_model, self.mj_data, self.index
        if period != self._period:  # (checked once per period value)
            self._n, self._period = self.substeps(period), period
        n = self._n
        if self.kind == "velocity" and self.time_constant == 0.0:  # ideal servo
            qvel = self._qvel
            qvel[:] = 0.0
            idx.forces(self._held, qvel)
            mujoco.mj_integratePos(m, self._qpos, qvel, period)
            mujoco.mj_forward(m, d)
        elif self.kind == "torque":
            if not idx.identity:
                self._qfrc[:] = 0.0
            idx.forces(self._held, self._qfrc)
            mujoco.mj_step(m, d, n)
        else:
            self._drive_steps(n)
        self.q, self.dq = idx.from_mujoco(self._qpos, self._qvel)

    def _drive_steps(self, n: int) -> None:
        """``n`` MuJoCo steps of the lagging servo: its computed torque at the start of each,
        held over it, then its reference moved by the step (:mod:`visadapt.sim.lagged_drive`)."""
        mujoco, m, d, drive = self.mujoco, self.mj_model, self.mj_data, self.drive
        qpos, qvel, before, moved = self._qpos, self._qvel, self._before, self._moved
        cmd = self._drive_command
        self.index.forces(self._held, cmd)
        drive.hold(cmd)
        M, qfrc, bias = self._M, self._qfrc, self._bias
        for _ in range(n):
            mujoco.mj_forward(m, d)
            mujoco.mj_fullM(m, d, M)
            np.add(M @ drive.acceleration(qvel), bias, out=qfrc)
            before[:] = qpos
            mujoco.mj_step(m, d)
            mujoco.mj_differentiatePos(m, moved, 1.0, before, qpos)
            drive.advance(moved)

    def dynamics(self, q, dq) -> tuple[np.ndarray, np.ndarray]:
        """``(M(q) (nv, nv) [kg m^2], bias C(q, dq) dq + g(q) (nv,) [N m])`` of the twin, in
        the Pinocchio model's joint order (for comparison with ``pin.crba`` / ``pin.rnea``)."""
        mujoco, m = self.mujoco, self.mj_model
        d = mujoco.MjData(m)
        self.index.to_mujoco(np.asarray(q, float), np.asarray(dq, float), d.qpos, d.qvel)
        mujoco.mj_forward(m, d)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        v = self.index.mj_v
        order = np.empty(m.nv, int)
        order[self.index.pin_v] = v
        return M[np.ix_(order, order)], d.qfrc_bias[order].copy()

    def agreement(self, samples: int = 50, seed: int = 0) -> tuple[float, float]:
        """Largest relative differences ``(mass matrix, bias forces)`` between the twin and
        Pinocchio (``crba``, ``rnea(q, dq, 0)``) over random states (configurations within the
        limits, unit-normal velocities [rad/s])."""
        import pinocchio as pin

        robot, rng = self.robot, np.random.default_rng(seed)
        data = robot.model.createData()
        eM = eb = 0.0
        for _ in range(samples):
            q, dq = robot.random_configuration(rng), rng.standard_normal(robot.nv)
            M, bias = self.dynamics(q, dq)
            Mp = pin.crba(robot.model, data, q)
            Mp = np.triu(Mp) + np.triu(Mp, 1).T
            bp = pin.rnea(robot.model, data, q, dq, np.zeros(robot.nv))
            eM = max(eM, float(np.abs(M - Mp).max() / np.abs(Mp).max()))
            eb = max(eb, float(np.abs(bias - bp).max() / np.abs(bp).max()))
        return eM, eb

    def describe(self) -> dict:
        """JSON-ready description for the run metadata: kind, engine and torque limits [N m]."""
        lim = [None if not np.isfinite(v) else float(v) for v in self.limits]
        out = {"kind": self.kind, "engine": f"mujoco {self.mujoco.__version__}",
               "integrator": "RK4", "integrator_step_s": self.step}
        if self.kind == "torque":
            out["torque_limits"] = lim
        else:
            out["servo_time_constant_s"] = self.time_constant
            if self.drive is not None:
                out["servo_bandwidth_per_s"] = self.drive.bandwidth
        if self.imperfections.mechanical:
            out["imperfections"] = self.imperfections.describe()
        return out
