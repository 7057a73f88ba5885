"""Tests of visadapt.sim: integrators, plant, sensors, the simulate loop and results.

The controllers here are test doubles implementing the controller protocol (see
visadapt.laws.Controller); they use the TRUE model where they need one.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pinocchio as pin
import pytest

from visadapt.camera.features import FeatureMeasurement
from visadapt.camera.pinhole import PinholeCamera
from visadapt.errors import InputError, InvalidTiming, RankDeficientJacobian, ShapeError
from visadapt.laws import StepResult
from visadapt.model.robot import RobotModel, load_robot
from visadapt.runtime.trajectories import Constant, PaperCircle
from visadapt.sim import (
    EXTRA_SUMMARY_KEYS,
    SUMMARY_KEYS,
    Bounds,
    Plant,
    SensorModel,
    SimulationResult,
    TorquePlant,
    VelocityPlant,
    load,
    rk4_held_torque,
    rk4_step,
    simulate,
)

# -- models -----------------------------------------------------------------------------------

L1, L2, L3 = 2.1, 2.1, 1.9
Q0_PAPER = np.array([np.pi / 3, np.pi / 4, -np.pi / 3])


def _paper_model(continuous: bool = False, limits: float = np.inf) -> pin.Model:
    """The paper's elbow arm (paper_3dof_model.md section 6), built by hand."""
    m = pin.Model()
    J = pin.JointModelRUBZ if continuous else pin.JointModelRZ
    big = np.full(1, 1e3)
    lo, hi = np.full(1, -limits), np.full(1, limits)

    def add(parent, placement, name):
        if continuous:
            return m.addJoint(parent, J(), placement, name)
        return m.addJoint(parent, J(), placement, name, big, big, lo, hi)

    j1 = add(0, pin.SE3.Identity(), "j1")
    m.appendBodyToJoint(j1, pin.Inertia(1.0, np.zeros(3), np.diag([0.0, 0.0, 0.2578])),
                        pin.SE3.Identity())
    j2 = add(j1, pin.SE3(pin.rpy.rpyToMatrix(np.pi / 2, 0, 0), np.array([0, 0, L1])), "j2")
    m.appendBodyToJoint(j2, pin.Inertia(1.5, np.array([L2 / 2, 0, 0]),
                                        np.diag([0, 0, 1.5 * L2**2 / 12])), pin.SE3.Identity())
    j3 = add(j2, pin.SE3(np.eye(3), np.array([L2, 0, 0])), "j3")
    m.appendBodyToJoint(j3, pin.Inertia(1.5, np.array([L3 / 2, 0, 0]),
                                        np.diag([0, 0, 1.5 * L3**2 / 12])), pin.SE3.Identity())
    m.addFrame(pin.Frame("tip", j3, pin.SE3(np.eye(3), np.array([L3, 0, 0])),
                         pin.FrameType.OP_FRAME))
    m.gravity.linear = np.array([0.0, 0.0, -9.8])
    return m


def paper_arm(continuous: bool = False, limits: float = np.inf, features=None) -> RobotModel:
    feats = np.zeros((1, 3)) if features is None else np.asarray(features, dtype=float)
    return RobotModel(model=_paper_model(continuous, limits), ee_frame="tip", features=feats,
                      name="paper_3dof_test")


def paper_camera(d_C: float = 6.0, width=None, height=None) -> PinholeCamera:
    """The paper's camera: axes (Y0, Z0, X0), offset d_C along Z_C, f beta = 192 px."""
    R = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    return PinholeCamera(fx=192.0, fy=192.0, rotation=R, translation=np.array([0, 0, d_C]),
                         width=width, height=height)


def test_fixture_matches_shipped_paper_urdf():
    """The hand-built arm used below is the shipped robots/paper_3dof URDF (same ABA, FK)."""
    from visadapt.model.catalog import PAPER_3DOF_URDF

    assert os.path.isfile(PAPER_3DOF_URDF)
    a, b = paper_arm(), load_robot("paper_3dof")
    rng = np.random.default_rng(0)
    for _ in range(5):
        q, v, tau = rng.uniform(-2, 2, 3), rng.uniform(-1, 1, 3), rng.uniform(-5, 5, 3)
        np.testing.assert_allclose(pin.aba(a.model, a.model.createData(), q, v, tau),
                                   pin.aba(b.model, b.model.createData(), q, v, tau), atol=1e-9)
        np.testing.assert_allclose(a.feature_positions(q), b.feature_positions(q), atol=1e-12)
    x0 = FeatureMeasurement(b, paper_camera())(Q0_PAPER, np.zeros(3))[0]
    np.testing.assert_allclose(x0, [72.07, 77.53], atol=5e-3)  # paper_3dof_model.md section 7


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5", features=[[0.0, 0.0, 0.0], [0.05, 0.0, 0.02], [0.0, 0.04, 0.0]])


@pytest.fixture(scope="module")
def ur5_camera():
    return PinholeCamera.look_at(eye=[1.2, 1.2, 1.0], target=[0.0, 0.2, 0.4], width=640,
                                 height=480, fx=500)


# -- test controllers (the protocol of visadapt.laws.Controller) ------------------


class _TestController:
    """Estimates layout: [a_d (n_d), a_z (n_z), a_zperp (n_p)]; rates from ``rate_fn``."""

    command_kind = "torque"
    name = "test"

    def __init__(self, n, est0=(1.0, 2.0, 3.0, 4.0), sizes=(1, 2, 1), rate_fn=None):
        self.n = n
        self._est = np.array(est0, dtype=float)
        self.sizes = sizes
        self.rate_fn = rate_fn
        self.calls = []

    @property
    def estimates(self):
        return self._est.copy()

    def set_estimates(self, v):
        self._est = np.array(v, dtype=float)

    def split_estimates(self, v):
        v = np.asarray(v, dtype=float)
        a, b, _ = self.sizes
        return (v[:a] if a else None), v[a:a + b], v[a + b:]

    def rates(self, t, q, dq):
        if self.rate_fn is None:
            return np.zeros_like(self._est)
        return self.rate_fn(t, self._est)

    def command(self, t, q, dq, x, dx, x_d):  # pragma: no cover - overridden
        return np.zeros(self.n)

    def step(self, t, *, q, dq, x, dx, x_d, dx_d, ddx_d):
        """The controller protocol: keyword-only inputs (the simulator's port calls this:
        the keyword protocol: no state interface here)."""
        self.calls.append(t)
        cmd = self.command(t, q, dq, x, dx, x_d)
        zero = np.zeros(self.n)
        return StepResult(command=cmd, rates=self.rates(t, q, dq), error=x - x_d,
                          z_hat=np.full(x.size // 2, 5.0), sigma_min=1.0, s=zero, dq_r=zero)


class ZeroTorque(_TestController):
    name = "zero-torque"

    def command(self, t, q, dq, x, dx, x_d):
        return np.zeros(self.n)


class ComputedTorquePD(_TestController):
    """tau = M(q) (Kp (q_ref - q) - Kd dq) + C(q, dq) dq + g(q) with the true model (a smooth
    joint-space law, stable under a 5 ms zero-order hold for these gains)."""

    name = "computed-torque-pd"

    def __init__(self, robot, q_ref, kp=50.0, kd=10.0, **kw):
        super().__init__(robot.nv, **kw)
        self.model = robot.model
        self.data = robot.model.createData()
        self.q_ref = np.asarray(q_ref, dtype=float)
        self.kp, self.kd = kp, kd

    def command(self, t, q, dq, x, dx, x_d):
        acc = self.kp * pin.difference(self.model, q, self.q_ref) - self.kd * dq
        return pin.rnea(self.model, self.data, q, dq, acc)


class TimeTorque(_TestController):
    """Open-loop torque a(t) (to see the zero-order hold)."""

    name = "time-torque"

    def command(self, t, q, dq, x, dx, x_d):
        return np.array([np.sin(20 * t), np.cos(15 * t), 0.5 * t])[: self.n] * 2.0


class OpenLoopVelocity(_TestController):
    command_kind = "velocity"
    name = "open-loop-velocity"

    def __init__(self, n, fn, **kw):
        super().__init__(n, **kw)
        self.fn = fn

    def command(self, t, q, dq, x, dx, x_d):
        return np.asarray(self.fn(t), dtype=float)


# -- integrators ------------------------------------------------------------------------------


def test_rk4_held_torque_fourth_order(ur5):
    """Error ratio ~16 when halving the step (UR5 falling under gravity, 0.25 s)."""
    m, d = ur5.model, ur5.model.createData()
    rng = np.random.default_rng(0)
    q0 = ur5.configuration(rng.uniform(-1, 1, 6))
    v0 = rng.uniform(-1, 1, 6)
    tau = np.zeros(6)
    T = 0.25

    def run(h):
        q, v = rk4_held_torque(m, d, q0, v0, tau, h, int(round(T / h)))
        return np.r_[q, v]

    ref = run(0.01 / 64)
    errs = [np.linalg.norm(run(h) - ref) for h in (0.01, 0.005, 0.0025)]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(14.0 < r < 18.0 for r in ratios), ratios


def test_rk4_step_fourth_order_oscillator():
    """Generic rk4_step on a harmonic oscillator (q in R^1 model): ratio ~16, exact solution."""
    m = pin.Model()
    m.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "j")

    def f(t, q, y):
        return y, -q

    def run(h):
        q, y = np.array([1.0]), np.array([0.0])
        for i in range(int(round(2.0 / h))):
            q, y = rk4_step(m, f, i * h, q, y, h)
        return abs(q[0] - np.cos(2.0))

    e = [run(h) for h in (0.1, 0.05, 0.025)]
    assert 15.0 < e[0] / e[1] < 17.0 and 15.0 < e[1] / e[2] < 17.0


def test_passive_energy_conserved(ur5):
    """tau = 0, no gravity: kinetic energy constant to 1e-9 (relative) over 2 s with RK4 1 ms."""
    model = pin.Model(ur5.model)
    model.gravity.linear = np.zeros(3)
    robot = RobotModel(model=model, ee_frame=ur5.ee_frame, features=ur5.features, name="ur5-0g")
    rng = np.random.default_rng(1)
    q0 = robot.configuration(rng.uniform(-1, 1, 6))
    dq0 = 3.0 * rng.uniform(-1, 1, 6)
    cam = PinholeCamera.look_at(eye=[3, 3, 3], target=[0, 0, 0.3])
    res = simulate(robot, cam, ZeroTorque(6), Constant(np.zeros(6)), q0, dq0, duration=2.0,
                   torque_limits=False, bounds=Bounds(max_error_px=1e9))
    assert res.status == "ok"
    data = model.createData()
    E = np.array([0.5 * v @ pin.crba(model, data, q) @ v for q, v in zip(res.q, res.dq,
                                                                         strict=True)])
    assert E[0] > 1.0
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-9


def test_continuous_joints_nq_ne_nv():
    """A (cos, sin) continuous-joint arm moves exactly like the same arm with angles."""
    a, b = paper_arm(continuous=False), paper_arm(continuous=True)
    assert b.nq == 6 and b.nv == 3
    cam = paper_camera()
    traj = PaperCircle()
    ra = simulate(a, cam, ComputedTorquePD(a, Q0_PAPER + 0.3), traj, Q0_PAPER, duration=0.5)
    rb = simulate(b, cam, ComputedTorquePD(b, b.configuration(Q0_PAPER + 0.3)), traj, Q0_PAPER,
                  duration=0.5)  # q0 given as angles
    assert ra.status == rb.status == "ok"
    angles_b = np.array([b.angles(q) for q in rb.q])
    np.testing.assert_allclose(angles_b, ra.q, atol=1e-10)
    np.testing.assert_allclose(rb.x, ra.x, atol=1e-8)


def test_continuous_mode_fourth_order():
    """Controller evaluated at every RK4 stage: the closed loop converges with order 4."""
    robot = paper_arm()
    cam = paper_camera()

    def run(h):
        ctrl = ComputedTorquePD(robot, Q0_PAPER + 0.5, est0=[1.0, 1.0, 1.0, 1.0],
                         rate_fn=lambda t, e: -e)
        r = simulate(robot, cam, ctrl, PaperCircle(), Q0_PAPER, duration=0.5,
                     control_period=0.02, integrator_step=h, mode="continuous")
        return np.r_[r.q[-1], r.dq[-1], r.estimates[-1]]

    ref = run(0.02 / 32)
    errs = [np.linalg.norm(run(h) - ref) for h in (0.02, 0.01, 0.005)]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(13.0 < r < 19.0 for r in ratios), (errs, ratios)
    # estimates: de/dt = -e integrated with the plant
    r = simulate(robot, cam, ComputedTorquePD(robot, Q0_PAPER, est0=[2.0, 2, 2, 2],
                                       rate_fn=lambda t, e: -e),
                 PaperCircle(), Q0_PAPER, duration=1.0, integrator_step=0.005,
                 mode="continuous")
    np.testing.assert_allclose(r.estimates[:, 0], 2.0 * np.exp(-r.t), rtol=1e-9)


# -- sampled loop: zero-order hold, forward Euler --------------------------------------------


def test_zoh_velocity_command_held():
    """Ideal velocity servo: q_k = q_0 + Tc * sum_{j<k} cmd(t_j) exactly; calls at t_k only."""
    robot = paper_arm()
    fn = lambda t: np.array([np.sin(3 * t), np.cos(2 * t), t])  # noqa: E731
    ctrl = OpenLoopVelocity(3, fn)
    Tc = 0.01
    res = simulate(robot, paper_camera(), ctrl, PaperCircle(), Q0_PAPER, duration=1.0,
                   control_period=Tc, integrator_step=0.002)
    assert res.status == "ok"
    np.testing.assert_allclose(ctrl.calls, np.arange(101) * Tc, atol=1e-12)
    cmds = np.array([fn(t) for t in res.t])
    expected = Q0_PAPER + Tc * np.vstack([np.zeros(3), np.cumsum(cmds[:-1], axis=0)])
    np.testing.assert_allclose(res.q, expected, atol=1e-12)
    np.testing.assert_allclose(res.dq_cmd, cmds)
    np.testing.assert_allclose(res.dq[1:], cmds[:-1])  # the servo velocity the camera saw
    assert np.all(np.isnan(res.tau))
    assert res.summary()["max_abs_torque"] is None


def test_zoh_torque_command_held():
    """Sampled mode holds tau(t_k) over the period: equal to a fine integration with constant
    torque, and different from applying tau(t) continuously."""
    robot = paper_arm()
    model = robot.model
    Tc = 0.02
    res = simulate(robot, paper_camera(), TimeTorque(3), PaperCircle(), Q0_PAPER, duration=0.1,
                   control_period=Tc, integrator_step=0.001, torque_limits=False)
    tau_k = res.tau[2]
    q, v = rk4_held_torque(model, model.createData(), res.q[2], res.dq[2], tau_k, Tc / 200, 200)
    np.testing.assert_allclose(np.r_[res.q[3], res.dq[3]], np.r_[q, v], atol=1e-11)
    np.testing.assert_array_equal(res.tau_applied, res.tau)
    cont = simulate(robot, paper_camera(), TimeTorque(3), PaperCircle(), Q0_PAPER,
                    duration=0.1, control_period=Tc, integrator_step=0.001,
                    torque_limits=False, mode="continuous")
    assert np.max(np.abs(cont.dq[-1] - res.dq[-1])) > 1e-3


def test_sampled_estimates_forward_euler():
    """Estimates: est_{k+1} = est_k + Tc * rates_k (constant rates: linear; -e: (1 - Tc)^k)."""
    robot = paper_arm()
    Tc = 0.01
    rate = np.array([0.5, -1.0, 2.0, 0.25])
    c1 = ComputedTorquePD(robot, Q0_PAPER, rate_fn=lambda t, e: rate)
    r1 = simulate(robot, paper_camera(), c1, PaperCircle(), Q0_PAPER, duration=0.5,
                  control_period=Tc, integrator_step=0.005)
    expected = np.array([1.0, 2.0, 3.0, 4.0]) + r1.t[:, None] * rate
    np.testing.assert_allclose(r1.estimates, expected, atol=1e-12)
    np.testing.assert_allclose(r1.a_d_hat[:, 0], expected[:, 0], atol=1e-12)
    np.testing.assert_allclose(r1.a_z_hat, expected[:, 1:3], atol=1e-12)
    np.testing.assert_allclose(r1.a_zperp_hat, expected[:, 3:], atol=1e-12)
    np.testing.assert_allclose(c1.estimates, expected[-1], atol=1e-12)  # last update not applied
    c2 = ComputedTorquePD(robot, Q0_PAPER, rate_fn=lambda t, e: -e)
    r2 = simulate(robot, paper_camera(), c2, PaperCircle(), Q0_PAPER, duration=0.5,
                  control_period=Tc, integrator_step=0.005)
    k = np.arange(r2.t.size)
    np.testing.assert_allclose(r2.estimates[:, 0], (1 - Tc) ** k, rtol=1e-12)


def test_continuous_mode_constant_rates_linear_estimates():
    robot = paper_arm()
    rate = np.array([0.5, -1.0, 2.0, 0.25])
    ctrl = ComputedTorquePD(robot, Q0_PAPER, rate_fn=lambda t, e: rate)
    res = simulate(robot, paper_camera(), ctrl, PaperCircle(), Q0_PAPER, duration=0.5,
                   control_period=0.01, integrator_step=0.005, mode="continuous")
    assert res.summary()["timing_mode"] == "continuous"
    expected = np.array([1.0, 2.0, 3.0, 4.0]) + res.t[:, None] * rate
    np.testing.assert_allclose(res.estimates, expected, atol=1e-12)
    np.testing.assert_allclose(ctrl.estimates, expected[-1], atol=1e-12)
    # the controller ran at every RK4 stage: 4 per step (+ the final record)
    assert len(ctrl.calls) == 4 * 100 + 1


def test_velocity_servo_lag():
    """First-order servo: dq reaches (1 - 1/e) of a step command after one time constant."""
    robot = paper_arm()
    cmd = np.array([0.2, -0.1, 0.3])
    ctrl = OpenLoopVelocity(3, lambda t: cmd)
    res = simulate(robot, paper_camera(), ctrl, PaperCircle(), Q0_PAPER, duration=0.5,
                   control_period=0.005, integrator_step=0.001,
                   plant=VelocityPlant(robot, time_constant=0.1, integrator_step=0.001))
    k = res.at(0.1)
    np.testing.assert_allclose(res.dq[k], cmd * (1 - np.exp(-1.0)), rtol=1e-8)
    assert res.metadata["plant"]["servo_time_constant_s"] == 0.1
    with pytest.raises(InvalidTiming):
        VelocityPlant(robot, time_constant=0.0005, integrator_step=0.001)


# -- the plant as a part: any Plant can take the Pinocchio plant's place ---------------------


class _CountingPlant(Plant):
    """A plant that is not a SimulatedPlant (as a real arm would be): it delegates to a
    TorquePlant and counts the calls the loop makes."""

    kind = "torque"

    def __init__(self, robot, **kw):
        self.inner = TorquePlant(robot, **kw)
        self.model, self.limits = robot.model, self.inner.limits
        self.saturates = self.inner.saturates
        self.holds, self.periods = 0, []

    def reset(self, q, dq):
        self.inner.reset(q, dq)

    q = property(lambda self: self.inner.q)
    dq = property(lambda self: self.inner.dq)

    def hold(self, command):
        self.holds += 1
        return self.inner.hold(command)

    def advance(self, period):
        self.periods.append(period)
        self.inner.advance(period)

    def describe(self):
        return {"kind": "torque", "counting": True}


def test_custom_plant_drives_the_loop(ur5, ur5_camera):
    """A Plant given to simulate() is driven by hold/advance exactly as the built-in one."""
    q_ref = ur5.configuration([0.3, -1.2, 1.4, -0.5, 1.2, 0.1])
    q0 = ur5.configuration([1.3, -0.2, 0.4, -1.5, 0.2, 1.1])
    traj = Constant(np.zeros(6))
    ref = simulate(ur5, ur5_camera, ComputedTorquePD(ur5, q_ref, kp=2000.0, kd=100.0), traj, q0,
                   duration=0.3)  # saturates at the UR5 effort limits
    plant = _CountingPlant(ur5)
    res = simulate(ur5, ur5_camera, ComputedTorquePD(ur5, q_ref, kp=2000.0, kd=100.0), traj, q0,
                   duration=0.3, plant=plant)
    assert ref.summary()["torque_saturation_events"] > 0
    for name, arr in ref.arrays().items():
        np.testing.assert_array_equal(getattr(res, name), arr, err_msg=name)
    assert plant.holds == ref.t.size and plant.periods == [0.005] * (ref.t.size - 1)
    assert res.metadata["plant"] == {"kind": "torque", "counting": True}
    np.testing.assert_array_equal(plant.q, res.q[-1])  # the last row is the plant's state


def test_custom_plant_checked():
    robot = paper_arm()
    args = (robot, paper_camera(), ZeroTorque(3), PaperCircle(), Q0_PAPER)
    with pytest.raises(InputError, match="continuous"):
        simulate(*args, duration=0.1, mode="continuous", plant=_CountingPlant(robot))
    with pytest.raises(InputError, match="does not match"):
        simulate(robot, paper_camera(), OpenLoopVelocity(3, lambda t: np.zeros(3)),
                 PaperCircle(), Q0_PAPER, duration=0.1, plant=_CountingPlant(robot))
    with pytest.raises(InputError, match="torque_limits"):
        simulate(*args, duration=0.1, torque_limits=5.0, plant=_CountingPlant(robot))
    with pytest.raises(InputError, match="Plant"):
        simulate(*args, duration=0.1, plant=object())
    with pytest.raises(InvalidTiming):  # a period that is not a whole number of RK4 steps
        TorquePlant(robot, integrator_step=0.002).substeps(0.005)
    with pytest.raises(InvalidTiming):
        VelocityPlant(robot, time_constant=0.0005, integrator_step=0.001)


def test_plants_hold_and_advance():
    """TorquePlant: saturated hold, RK4 advance; VelocityPlant: q += T cmd, dq = cmd."""
    robot = paper_arm()
    model = robot.model
    tp = TorquePlant(robot, torque_limits=2.0, integrator_step=0.001)
    tp.reset(Q0_PAPER.copy(), np.zeros(3))
    np.testing.assert_array_equal(tp.hold(np.array([5.0, -5.0, 1.0])), [2.0, -2.0, 1.0])
    tp.advance(0.005)
    q, v = rk4_held_torque(model, model.createData(), Q0_PAPER, np.zeros(3),
                           np.array([2.0, -2.0, 1.0]), 0.001, 5)
    np.testing.assert_array_equal(np.r_[tp.q, tp.dq], np.r_[q, v])
    np.testing.assert_array_equal(tp.clipped(np.array([[5.0, 1.0, -3.0]])), [[True, False, True]])
    vp = VelocityPlant(robot)
    vp.reset(Q0_PAPER.copy(), np.zeros(3))
    cmd = np.array([0.1, -0.2, 0.3])
    vp.hold(cmd)
    vp.advance(0.01)
    np.testing.assert_allclose(vp.q, Q0_PAPER + 0.01 * cmd, atol=1e-15)
    np.testing.assert_array_equal(vp.dq, cmd)
    assert not vp.clipped(np.full((4, 3), 1e9)).any()


# -- validation and abort ---------------------------------------------------------------------


def test_invalid_timing_and_inputs():
    robot = paper_arm()
    cam = paper_camera()
    args = (robot, cam, ZeroTorque(3), PaperCircle(), Q0_PAPER)
    with pytest.raises(InvalidTiming):
        simulate(*args, duration=1.0, control_period=0.005, integrator_step=0.002)
    with pytest.raises(InvalidTiming):
        simulate(*args, duration=1.0, control_period=0.005, integrator_step=0.0)
    with pytest.raises(InvalidTiming):
        simulate(*args, duration=0.001, control_period=0.005)
    with pytest.raises(InvalidTiming):  # any positive frame period is valid (issue 12)
        simulate(*args, duration=1.0, sensors=SensorModel(frame_period=-0.007))
    with pytest.raises(InputError):
        simulate(*args, duration=1.0, mode="sampled-ish")
    with pytest.raises(InputError):
        simulate(*args, duration=1.0, mode="continuous", sensors=SensorModel(noise_px=1.0))
    with pytest.raises(ShapeError):
        simulate(robot, cam, ZeroTorque(3), Constant(np.zeros(4)), Q0_PAPER, duration=1.0)
    with pytest.raises(ShapeError):
        simulate(robot, cam, ZeroTorque(3), PaperCircle(), np.zeros(2), duration=1.0)
    with pytest.raises(ShapeError):
        simulate(*args, duration=1.0, torque_limits=[1.0, 2.0])

    class BadSize(ZeroTorque):
        def command(self, t, q, dq, x, dx, x_d):
            return np.zeros(2)

    with pytest.raises(ShapeError):
        simulate(robot, cam, BadSize(3), PaperCircle(), Q0_PAPER, duration=1.0)
    with pytest.raises(InputError):
        SensorModel(velocity="magic")
    with pytest.raises(InputError):
        SensorModel(latency_frames=-1)


def _check_saved(res, tmp_path):
    folder = res.save(str(tmp_path / "run"))
    assert os.path.isfile(os.path.join(folder, "result.npz"))
    with open(os.path.join(folder, "summary.json"), encoding="utf-8") as fh:
        summary = json.load(fh)  # strict JSON (NaN written as null)
    assert summary["status"] == res.status
    back = load(folder)
    assert back.status == res.status
    for name, arr in res.arrays().items():
        np.testing.assert_array_equal(getattr(back, name), arr, err_msg=name)
    assert back.summary() == json.loads(json.dumps(res.summary()))
    return summary


def test_abort_joint_speed_keeps_data(tmp_path):
    class Kick(ZeroTorque):
        def command(self, t, q, dq, x, dx, x_d):
            return np.full(3, 1e4 if t >= 0.1 else 0.0)

    robot = paper_arm()
    res = simulate(robot, paper_camera(), Kick(3), PaperCircle(), Q0_PAPER, duration=2.0,
                   torque_limits=False, bounds=Bounds(max_joint_speed=20.0))
    assert res.status.startswith("aborted: joint speed")
    assert 0.1 < res.t[-1] < 0.3
    n = res.t.size
    assert all(a.shape[0] == n for a in res.arrays().values())
    assert np.all(np.isfinite(res.q))
    summary = _check_saved(res, tmp_path)
    assert summary["status"].startswith("aborted: joint speed")


def test_abort_non_finite_and_controller_fault(tmp_path):
    class NaNAfter(ZeroTorque):
        def command(self, t, q, dq, x, dx, x_d):
            return np.full(3, np.nan if t >= 0.05 else 0.0)

    class Fault(ZeroTorque):
        def step(self, t, **inputs):
            if t >= 0.05:
                raise RankDeficientJacobian(1e-9, 1e-6)
            return super().step(t, **inputs)

    robot = paper_arm()
    for mode in ("sampled", "continuous"):
        r1 = simulate(robot, paper_camera(), NaNAfter(3), PaperCircle(), Q0_PAPER,
                      duration=1.0, mode=mode)
        assert r1.status.startswith("aborted: non-finite"), r1.status
        r2 = simulate(robot, paper_camera(), Fault(3), PaperCircle(), Q0_PAPER, duration=1.0,
                      mode=mode)
        assert r2.status.startswith("aborted: controller RankDeficientJacobian"), r2.status
        assert r2.t[-1] <= 0.05 + 1e-12
    summary = _check_saved(r1, tmp_path)
    assert set(summary) == set(SUMMARY_KEYS) | set(EXTRA_SUMMARY_KEYS)


def test_abort_feature_behind_camera(tmp_path):
    """Camera 0.5 m behind the base: turning joint 1 brings the tip behind it (z = x0 + 0.5)."""
    robot = paper_arm()
    ctrl = OpenLoopVelocity(3, lambda t: np.array([1.0, 0.0, 0.0]))
    res = simulate(robot, paper_camera(d_C=0.5), ctrl, PaperCircle(), Q0_PAPER, duration=5.0,
                   bounds=Bounds(max_error_px=1e12))
    assert res.status.startswith("aborted: feature point 0 at or behind the camera"), res.status
    assert res.z[-1, 0] <= 0 < res.z[-2, 0]
    _check_saved(res, tmp_path)


def test_abort_image_error():
    robot = paper_arm()
    res = simulate(robot, paper_camera(), ZeroTorque(3), PaperCircle(), Q0_PAPER, duration=3.0,
                   bounds=Bounds(max_error_px=20.0))
    assert res.status.startswith("aborted: image error")
    assert res.error_norm[-1] > 20.0 >= res.error_norm[-2]


def test_aborted_instant_keeps_what_its_phases_produced():
    """The abort row holds the phases before the failed check and NaN after it."""
    robot = paper_arm()
    behind = simulate(robot, paper_camera(d_C=0.5),
                      OpenLoopVelocity(3, lambda t: np.array([1.0, 0.0, 0.0])), PaperCircle(),
                      Q0_PAPER, duration=5.0, bounds=Bounds(max_error_px=1e12))
    last = {name: arr[-1] for name, arr in behind.arrays().items()}
    assert behind.status.startswith("aborted: feature point")
    assert np.isfinite(last["q"]).all() and np.isfinite(last["z"]).all()  # measured
    assert np.isnan(last["x_meas"]).all() and np.isnan(last["dq_cmd"]).all()  # never delivered
    assert np.isnan(last["sigma_min"]) and np.isfinite(behind.dq_cmd[-2]).all()
    err = simulate(robot, paper_camera(), ZeroTorque(3), PaperCircle(), Q0_PAPER, duration=3.0,
                   bounds=Bounds(max_error_px=20.0))
    assert err.status.startswith("aborted: image error")
    assert np.isfinite(err.tau[-1]).all() and np.isnan(err.tau_applied[-1]).all()  # not held


def test_bad_command_shape_raises_in_continuous_mode():
    class BadSize(ZeroTorque):
        def command(self, t, q, dq, x, dx, x_d):
            return np.zeros(2)

    with pytest.raises(ShapeError, match="controller command"):
        simulate(paper_arm(), paper_camera(), BadSize(3), PaperCircle(), Q0_PAPER, duration=0.1,
                 mode="continuous")


# -- summary and files ------------------------------------------------------------------------


def test_summary_contract_and_roundtrip(tmp_path, ur5, ur5_camera):
    q_ref = ur5.configuration([0.3, -1.2, 1.4, -0.5, 1.2, 0.1])
    q0 = ur5.configuration([0.25, -1.1, 1.3, -0.4, 1.1, 0.0])
    xs = FeatureMeasurement(ur5, ur5_camera)(q_ref, np.zeros(6))[0]
    ctrl = ComputedTorquePD(ur5, q_ref, kp=400.0, kd=40.0)
    res = simulate(ur5, ur5_camera, ctrl, Constant(xs), q0, duration=6.0)
    assert res.status == "ok"
    s = res.summary()
    assert list(s) == list(SUMMARY_KEYS) + list(EXTRA_SUMMARY_KEYS)
    assert set(s["error_px_at"]) == {"1", "5"}
    assert s["initial_error_px"] > 10 and s["final_error_px"] < 1e-3
    assert s["rms_error_last_5s_px"] < s["max_error_px"] == pytest.approx(s["initial_error_px"])
    assert len(s["max_abs_torque"]) == 6
    assert s["controller"] == "computed-torque-pd" and s["robot"] == "ur5"
    assert s["estimated_depth_range_m"] == [5.0, 5.0] and not s["estimated_depth_crossed_zero"]
    assert s["duration_s"] == 6.0 and s["control_period_s"] == 0.005
    assert s["integrator_step_s"] == 0.001 and s["timing_mode"] == "sampled"
    z = FeatureMeasurement(ur5, ur5_camera)(q0, np.zeros(6))[2]
    assert s["true_depth_range_m"][0] <= z.min() and s["true_depth_range_m"][1] >= z.max()
    assert res.x.shape == (res.t.size, 6) and res.z.shape == (res.t.size, 3)
    assert s["torque_saturation_events"] == 0 and s["joint_limit_violations"] == 0
    assert s["features_outside_image"] == 0
    assert s["wall_time_s"] > 0
    _check_saved(res, tmp_path)
    for name in ("t", "q", "dq", "tau", "x", "x_d", "z", "z_hat", "a_d_hat", "a_z_hat",
                 "a_zperp_hat", "sigma_min"):
        assert name in np.load(os.path.join(tmp_path, "run", "result.npz")).files


def test_torque_saturation_counted(ur5, ur5_camera):
    q_ref = ur5.configuration([0.3, -1.2, 1.4, -0.5, 1.2, 0.1])
    q0 = ur5.configuration([1.3, -0.2, 0.4, -1.5, 0.2, 1.1])
    traj = Constant(np.zeros(6))
    ctrl = ComputedTorquePD(ur5, q_ref, kp=2000.0, kd=100.0)
    res = simulate(ur5, ur5_camera, ctrl, traj, q0, duration=0.5)  # effortLimit: 150/28 N m
    limits = np.array(ur5.model.effortLimit)
    s = res.summary()
    assert s["torque_saturation_events"] > 0
    assert np.all(np.abs(res.tau_applied) <= limits + 1e-12)
    assert np.max(np.abs(res.tau)) > limits.max()
    np.testing.assert_array_equal(res.saturated, np.abs(res.tau) > limits)
    free = simulate(ur5, ur5_camera, ComputedTorquePD(ur5, q_ref, kp=2000.0, kd=100.0), traj, q0,
                    duration=0.5, torque_limits=False)
    assert free.summary()["torque_saturation_events"] == 0
    assert np.max(np.abs(free.tau_applied)) > limits.max()
    assert TorquePlant(ur5, torque_limits=10.0).limits.tolist() == [10.0] * 6


def test_joint_limits_and_outside_image_counted():
    robot = paper_arm(limits=1.2)
    ctrl = OpenLoopVelocity(3, lambda t: np.array([1.0, 0.0, 0.0]))
    cam = paper_camera(width=90, height=110)
    res = simulate(robot, cam, ctrl, PaperCircle(), Q0_PAPER, duration=0.5)
    s = res.summary()
    # q1 = pi/3 + t exceeds 1.2 rad after t = 0.153 s
    assert s["joint_limit_violations"] == int(np.sum(res.q[:, 0] > 1.2)) > 0
    assert s["features_outside_image"] == int(np.sum(~cam.in_image(res.x))) > 0


def test_progress_bar(capsys):
    robot = paper_arm()
    simulate(robot, paper_camera(), ZeroTorque(3), PaperCircle(), Q0_PAPER, duration=0.2,
             progress=True)
    err = capsys.readouterr().err
    assert "simulate [" in err and "100.0%" in err


def test_paper_case_runs_the_full_grid():
    """30 s, 3 DOF, 5 ms control, 1 ms RK4: every sample recorded. Its speed is a benchmark
    row (`scripts/bench.py`, "simulation paper"), not a timed test."""
    robot = paper_arm()
    res = simulate(robot, paper_camera(), ZeroTorque(3), PaperCircle(), Q0_PAPER, duration=30.0)
    assert res.status == "ok" and res.t.size == 6001
    np.testing.assert_allclose(np.diff(res.t), 0.005, atol=1e-12)


# -- sensors ----------------------------------------------------------------------------------


def test_true_image_velocity_matches_finite_difference(ur5, ur5_camera):
    """dx = N(x) rdot / z equals the time derivative of the projection along (q, dq)."""
    meas = FeatureMeasurement(ur5, ur5_camera)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = ur5.configuration(rng.uniform(-1.5, 1.5, 6))
        v = rng.uniform(-1, 1, 6)
        x, dx, z = meas(q, v)
        eps = 1e-6
        xp = meas(pin.integrate(ur5.model, q, eps * v), v)[0]
        xm = meas(pin.integrate(ur5.model, q, -eps * v), v)[0]
        np.testing.assert_allclose(dx, (xp - xm) / (2 * eps), rtol=1e-6, atol=1e-5)
        pts = ur5.feature_positions(q)
        np.testing.assert_allclose(x, ur5_camera.project(pts).ravel(), atol=1e-9)
        np.testing.assert_allclose(z, ur5_camera.depth(pts), atol=1e-12)


def _open_loop_run(sensors, duration=1.0):
    """Smooth, measurement-independent motion: x_true does not depend on the sensor model."""
    robot = paper_arm()
    ctrl = ComputedTorquePD(robot, Q0_PAPER + np.array([0.3, -0.2, 0.25]), kp=20.0, kd=6.0)
    return simulate(robot, paper_camera(), ctrl, PaperCircle(), Q0_PAPER, duration=duration,
                    sensors=sensors)


def test_ideal_sensor_default():
    res = _open_loop_run(None, duration=0.2)
    np.testing.assert_array_equal(res.x_meas, res.x)
    np.testing.assert_array_equal(res.dx_meas, res.dx)


def test_sensor_noise_seeded_and_quantised():
    a = _open_loop_run(SensorModel(noise_px=0.5, seed=7))
    b = _open_loop_run(SensorModel(noise_px=0.5, seed=7))
    c = _open_loop_run(SensorModel(noise_px=0.5, seed=8))
    np.testing.assert_array_equal(a.x_meas, b.x_meas)
    assert not np.array_equal(a.x_meas, c.x_meas)
    np.testing.assert_array_equal(a.x, c.x)
    noise = (a.x_meas - a.x).ravel()
    assert noise.size == 402  # 4 sigma bounds on 402 samples
    assert abs(noise.std() - 0.5) < 0.07 and abs(noise.mean()) < 0.1
    q = _open_loop_run(SensorModel(quantize=True))
    np.testing.assert_array_equal(q.x_meas, np.round(q.x))
    assert np.max(np.abs(q.x_meas - q.x)) <= 0.5


def test_sensor_frame_rate_hold_and_latency():
    ref = _open_loop_run(None)
    m = 4  # frame period = 4 control periods
    held = _open_loop_run(SensorModel(frame_period=0.02))
    idx = (np.arange(ref.t.size) // m) * m
    np.testing.assert_array_equal(held.x_meas, ref.x[idx])
    np.testing.assert_array_equal(held.dx_meas, ref.dx[idx])
    k = 3
    late = _open_loop_run(SensorModel(frame_period=0.02, latency_frames=k))
    lag_idx = np.maximum(idx - k * m, 0)
    np.testing.assert_array_equal(late.x_meas, ref.x[lag_idx])
    lat1 = _open_loop_run(SensorModel(latency_frames=2))  # frames at the control rate
    np.testing.assert_array_equal(lat1.x_meas[2:], ref.x[:-2])
    np.testing.assert_array_equal(lat1.x_meas[:3], np.repeat(ref.x[:1], 3, axis=0))


def test_sensor_difference_velocity_close_to_true():
    ref = _open_loop_run(None)
    raw = _open_loop_run(SensorModel(velocity="difference", velocity_filter=0.0))
    # a backward difference is the true velocity half a period earlier, to O(Tc^2)
    mid = 0.5 * (ref.dx[1:] + ref.dx[:-1])
    scale = np.max(np.abs(ref.dx))
    assert scale > 5.0
    assert np.max(np.abs(raw.dx_meas[1:] - mid)) < 1e-3 * scale
    filt = _open_loop_run(SensorModel(velocity="difference", velocity_filter=0.01))
    after = ref.t > 0.1
    err = np.abs(filt.dx_meas[after] - ref.dx[after])
    assert np.max(err) < 0.05 * scale
    np.testing.assert_array_equal(filt.dx_meas[0], 0.0)
    noisy = _open_loop_run(SensorModel(velocity="difference", noise_px=0.2,
                                       velocity_filter=0.02))
    assert np.all(np.isfinite(noisy.dx_meas))


def test_load_missing_folder(tmp_path):
    with pytest.raises(InputError):
        SimulationResult.load(str(tmp_path / "nothing"))
