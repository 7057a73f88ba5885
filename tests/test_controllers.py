"""The three laws: eq. 23 exactness (with the damped inverse active at a realistic sigma_min,
on an arm with nq != nv and with user dynamic coordinates carrying a known offset, on both
backends), the closed-loop identity eq. 27, the torque law against Pinocchio's M, C, g, the
energy balance of Theorem 1's V1, gain validation, and the controllers' typed errors."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest
from conftest import camera_for, robot, step_inputs, user_offset_dynamics

from visadapt.adaptation.parameter_sets import KinematicBox
from visadapt.errors import InvalidGain, NonFiniteInput, RankDeficientJacobian, ShapeError
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.experiments.scenarios.paper import paper_scenario
from visadapt.laws import (
    Gains,
    InverseJacobianController,
    KinematicController,
    Robustness,
    TransposeJacobianController,
)
from visadapt.laws.robust import LAMBDA_AT_ZERO, least_squares_inverse
from visadapt.regressors import image as im
from visadapt.regressors import unknowns as P
from visadapt.regressors.dynamic import DynamicRegressor
from visadapt.regressors.image import ImageRegressor

BACKENDS = ("numpy", "numba")

def rel(a, b):
    return np.abs(np.asarray(a) - np.asarray(b)).max() / max(1.0, np.abs(b).max())


class Flow:
    """The closed-loop flow at one instant: true measurements from the true model."""

    def __init__(self, r, cam, traj_fn):
        self.r, self.cam, self.traj = r, cam, traj_fn
        self.data = r.model.createData()

    def measure(self, q, dq):
        model, data, fid = self.r.model, self.data, self.r.frame_id
        pin.forwardKinematics(model, data, q, dq)
        pin.updateFramePlacements(model, data)
        M = data.oMf[fid]
        v = pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        pts = M.translation + self.r.features @ M.rotation.T
        rdot = v.linear + np.cross(v.angular, pts - M.translation)
        x = self.cam.project(pts)
        z = self.cam.depth(pts)
        dx = np.array([self.cam.interaction_matrix(x[k]) @ rdot[k] / z[k] for k in range(len(z))])
        return x.ravel(), dx.ravel()


def circle(n_pts, center, radius=20.0):
    """A desired circle per point (analytic derivatives), offsets kept between points."""
    center = np.asarray(center, float).reshape(-1, 2)

    def traj(t):
        w = np.pi / 3
        c, s = np.cos(w * t), np.sin(w * t)
        off = np.array([c, s]) * radius
        d_off = np.array([-s, c]) * radius * w
        dd_off = -off * w * w
        return ((center + off).ravel(), np.tile(d_off, n_pts), np.tile(dd_off, n_pts))

    return traj


PANDA_READY = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])


def setups():
    """The cases of the law checks: the paper case (paper coordinates, user dynamic coordinates
    with split gravity), the Panda with 1 and 3 points (generic unknowns, base dynamics), the
    Kinova (continuous joints: nq = 9, nv = 6) and the UR5 with user dynamic coordinates
    carrying a known offset pi0 != 0."""
    out = []
    sc = paper_scenario()
    out.append(SimpleNamespace(
        name="paper", r=sc.robot, cam=sc.camera, reg=sc.image, dyn=sc.dynamics, traj=sc.trajectory,
        a_z=sc.a_z_hat0, a_p=sc.a_zperp_hat0, a_d=sc.a_d_hat0, true_z=sc.a_z, true_p=sc.a_zperp,
        true_d=sc.a_d, gains=Gains.paper(), q0=np.array([np.pi / 3, np.pi / 4, -np.pi / 3]),
        spread=0.0))
    for n_pts in (1, 3):
        r = robot("panda", n_pts)
        cam = camera_for(r)
        reg = ImageRegressor(r, P.camera_generic(), P.kinematics_generic(r))
        dyn = DynamicRegressor(r.model)
        rng = np.random.default_rng(3)
        a_z, a_p = reg.coordinates(cam.perturbed(rng), P.robot_translations(r) * 1.1)
        true_z, true_p = reg.coordinates(cam)
        q = r.configuration(PANDA_READY)
        x0 = cam.project(r.feature_positions(q)).ravel()
        gains = Gains(alpha=5.0, K=10.0, K1=1e-6, Gamma_d=1.0, Gamma_z=1e-3, Gamma_perp=1e-2)
        a_true = dyn.true_parameters(r.model)
        out.append(SimpleNamespace(
            name=f"panda-{n_pts}pt", r=r, cam=cam, reg=reg, dyn=dyn, traj=circle(n_pts, x0 + 5.0),
            a_z=a_z, a_p=a_p, a_d=0.5 * a_true, true_z=true_z, true_p=true_p, true_d=a_true,
            gains=gains, q0=q, spread=0.1))
    for name in ("kinova", "ur5"):
        sc = arm_scenario(robot(name), mode="paper")
        dyn, a_true = (sc.dynamics, sc.a_d) if name == "kinova" else user_offset_dynamics(sc.robot)
        out.append(SimpleNamespace(
            name=name if name == "kinova" else "ur5-user-pi0", r=sc.robot, cam=sc.camera,
            reg=sc.image, dyn=dyn, traj=sc.trajectory, a_z=sc.a_z_hat0, a_p=sc.a_zperp_hat0,
            a_d=0.5 * a_true, true_z=sc.a_z, true_p=sc.a_zperp, true_d=a_true, gains=sc.gains,
            q0=sc.q0, spread=0.1))
    return out


SETUPS = setups()


def start(setup, rng):
    """A well-conditioned configuration near the task (the paper's q(0), or near q0)."""
    r = setup.r
    if not setup.spread:
        return r.configuration(setup.q0) if setup.q0.size == r.nv else setup.q0
    return r.configuration(r.angles(setup.q0) + setup.spread * rng.standard_normal(r.nv))


def make(setup, law, backend="numpy", **kw):
    s = setup
    return law(s.reg, s.dyn, s.gains, a_z_hat=s.a_z, a_zperp_hat=s.a_p, a_d_hat=s.a_d,
               backend=backend, **kw)


LAWS = [InverseJacobianController, TransposeJacobianController]


def lam_of(sigma, threshold, lam_max):
    """Robust mode's damping lambda(sigma) (robust.py docstring), written out here."""
    return lam_max * max(0.0, 1.0 - (sigma / threshold) ** 2) ** 2


def flow_difference(ctrl, flow, traj, t, q, dq, h=1e-4):
    """(result at t, at t + h/2, at t - h/2, derivative of dq_r) along the closed-loop flow: q
    moves with dq, the estimates with their rates at t, x with the true camera. The derivative
    is Richardson's extrapolation (4 D(h/2) - D(h)) / 3 of two central differences D: its
    truncation error is O(h^4), so h can be large enough that rounding (amplified by the
    pseudo-inverse's condition) stays near 1e-8 relative on every CPU; a plain central
    difference at h = 1e-6 sat at 1.1e-6 on the 3-point Panda."""
    est = ctrl.estimates
    model = flow.r.model

    def at(tt, qq, ee):
        ctrl.set_estimates(ee)
        x, dx = flow.measure(qq, dq)
        return ctrl.step(tt, **step_inputs(qq, dq, x, dx, traj(tt)))

    res = at(t, q, est)

    def central(k):
        plus = at(t + k, pin.integrate(model, q, k * dq), est + k * res.rates)
        minus = at(t - k, pin.integrate(model, q, -k * dq), est - k * res.rates)
        return plus, minus, (plus.dq_r - minus.dq_r) / (2 * k)

    _, _, wide = central(h)
    plus, minus, narrow = central(h / 2)
    ctrl.set_estimates(est)
    return res, plus, minus, (4.0 * narrow - wide) / 3.0


EQ23_TOL = 1e-6


def leaking_box(s):
    """A parameter box 0.1 % around the setup's initial kinematic estimates: their leakage
    radius is far below a 10 % offset, so the switching leakage is fully on there."""
    r_z, r_p = 1e-3 * np.abs(s.a_z) + 1e-12, 1e-3 * np.abs(s.a_p) + 1e-12
    return KinematicBox(s.a_z - r_z, s.a_z + r_z, s.a_p - r_p, s.a_p + r_p)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("variant", ["paper-mode", "robust-damped", "posture", "robust-damped-posture",
                                     "robust-leaking", "robust-dead-zone"])
@pytest.mark.parametrize("law", LAWS, ids=lambda c: c.name)
@pytest.mark.parametrize("setup", SETUPS, ids=lambda s: s.name)
def test_eq23_matches_central_difference_of_dq_r_along_the_closed_loop_flow(setup, law, variant,
                                                                              backend):
    """q_r-ddot (eq. 23, analytic, estimate rates included) == d/dt q_r-dot along the flow.

    robust-damped: the damped inverse at a realistic sigma_min (threshold 1.5 sigma, lambda_max
    0.5 of it, so lambda ~ 0.23 sigma), where the rate of lambda matters: without it the
    check fails (the term is rebuilt here from the reference image model and removed)."""
    h = 1e-4
    s = setup
    rng = np.random.default_rng(7)
    t = 0.7
    q = start(s, rng)
    dq = 0.3 * rng.standard_normal(s.r.nv)
    flow = Flow(s.r, s.cam, s.traj)
    x, dx = flow.measure(q, dq)
    x_d, dx_d, _ = s.traj(t)
    rb, posture = None, {}
    if "posture" in variant:
        posture = {"posture_gain": 1.5, "q_rest": s.r.configuration(0.2 * np.ones(s.r.nv))}
    if variant.startswith("robust-damped"):
        sigma = make(s, law, backend).step(t, **step_inputs(q, dq, x, dx, s.traj(t))).sigma_min
        rb = Robustness(damping_sigma=1.5 * sigma)
    bounded = {}
    if variant == "robust-leaking":  # the switching leakage fully on: a box far inside the estimates' offset
        rb = Robustness(damping_sigma=0.0, guard_sigma=0.0)
        bounded = {"parameter_set": leaking_box(s)}
    if variant == "robust-dead-zone":  # the zone's factor strictly between 0 and 1 (u = 0.43)
        rb = Robustness(damping_sigma=0.0, guard_sigma=0.0, dead_zone=0.7 * float(np.linalg.norm(x - x_d)))
    ctrl = make(s, law, backend, robust=rb, **posture, **bounded)
    if rb is not None:
        ctrl.start(0.0, q=q, x=x, x_d=s.traj(0.0)[0])
    if bounded:
        a = ctrl.estimates.copy()
        a[ctrl.p:] *= 1.1
        ctrl.set_estimates(a)
        plain = make(s, law, backend, robust=rb)
        plain.start(0.0, q=q, x=x, x_d=s.traj(0.0)[0])
        plain.set_estimates(a)
        inputs = step_inputs(q, dq, x, dx, s.traj(t))
        assert rel(ctrl.step(t, **inputs).rates, plain.step(t, **inputs).rates) > 1e-3  # it leaks
    if variant == "robust-dead-zone":  # it acts: the kinematic rates shrink, not vanish
        inputs = step_inputs(q, dq, x, dx, s.traj(t))
        open_zone = make(s, law, backend, robust=replace(rb, dead_zone=0.0))
        open_zone.start(0.0, q=q, x=x, x_d=s.traj(0.0)[0])
        ratio = (np.linalg.norm(ctrl.step(t, **inputs).rates[ctrl.p:])
                 / np.linalg.norm(open_zone.step(t, **inputs).rates[ctrl.p:]))
        assert 0.05 < ratio < 0.95, ratio
    res, plus, minus, fd = flow_difference(ctrl, flow, s.traj, t, q, dq, h)
    assert res.damped == variant.startswith("robust-damped")
    assert np.abs(res.ddq_r).max() > 1e-3  # a nontrivial reference acceleration
    assert rel(res.ddq_r, fd) < EQ23_TOL, (rel(res.ddq_r, fd), res.ddq_r, fd)
    if rb is None or posture or bounded or variant == "robust-dead-zone":
        return
    d, lam_max = rb.damping_sigma, LAMBDA_AT_ZERO * rb.damping_sigma
    lam = lam_of(res.sigma_min, d, lam_max)
    assert lam > 0.1 * res.sigma_min
    # the damped inverse, independently: dq_r = J^T (J J^T + lambda^2 I)^-1 z_hat dx_r
    _, a_z, a_p = ctrl.split_estimates()
    J = im.J_star(s.reg.evaluate(q), x, x_d, a_z, a_p)
    G = np.linalg.inv(J @ J.T + lam**2 * np.eye(J.shape[0]))
    y = G @ (np.repeat(res.z_hat, 2) * (dx_d - s.gains.alpha * (x - x_d)))
    assert rel(res.dq_r, J.T @ y) < 1e-10
    # the lambda-dot term of eq. 23: -2 lambda lambda' J^T G y; without it the check fails
    dlam = (lam_of(plus.sigma_min, d, lam_max) - lam_of(minus.sigma_min, d, lam_max)) / h  # at +-h/2
    term = -2.0 * lam * dlam * (J.T @ (G @ y))
    assert rel(res.ddq_r - term, fd) > 10 * EQ23_TOL, (rel(res.ddq_r - term, fd), term)


@pytest.mark.parametrize("setup", SETUPS, ids=lambda s: s.name)
def test_closed_loop_identity_eq27(setup):
    """z Dx' + 1/2 z' Dx = -alpha z Dx - Y_perp(q, q_r') Da_perp + Y_z*(q, q_r', x+x_d, x_r') Da_z + J* s."""
    s = setup
    r, reg, traj, gains = s.r, s.reg, s.traj, s.gains
    a_z_hat, a_p_hat = s.a_z, s.a_p
    ctrl = make(s, InverseJacobianController)
    a_z, a_p = s.true_z, s.true_p
    flow = Flow(r, s.cam, traj)
    rng = np.random.default_rng(11)
    for _ in range(3):
        t = rng.uniform(0, 6)
        q = start(s, rng)
        dq = 0.3 * rng.standard_normal(r.nv)
        x, dx = flow.measure(q, dq)
        x_d, dx_d, _ = traj(t)
        res = ctrl.step(t, **step_inputs(q, dq, x, dx, traj(t)))
        terms = reg.evaluate(q)
        z = np.repeat(im.depth(terms, a_z), 2)
        zdot = np.repeat(im.J_z(terms, a_z) @ dq, 2)
        e, de = x - x_d, dx - dx_d
        lhs = z * de + 0.5 * zdot * e
        dx_r = dx_d - gains.alpha * e
        rhs = (-gains.alpha * z * e - im.Y_z_perp(terms, res.dq_r) @ (a_p_hat - a_p)
               + im.Y_z_star(terms, res.dq_r, x + x_d, dx_r) @ (a_z_hat - a_z)
               + im.J_star(terms, x, x_d, a_z, a_p) @ res.s)
        assert rel(lhs, rhs) < 1e-9


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("law", LAWS, ids=lambda c: c.name)
@pytest.mark.parametrize("setup", SETUPS, ids=lambda s: s.name)
def test_torque_law_against_pinocchio_dynamics(setup, law, backend):
    """With the true dynamic parameters, tau - feedback = M(q) ddq_r + C(q, dq) dq_r + g(q)
    (eqs. 28 / 35, Property 4), M, C, g from Pinocchio directly: this includes the known torque
    Y_full pi0 of user coordinates with an offset (ur5-user-pi0), split gravity (paper)."""
    s = setup
    ctrl = law(s.reg, s.dyn, s.gains, a_z_hat=s.a_z, a_zperp_hat=s.a_p, a_d_hat=s.true_d,
               backend=backend)
    model, data = s.r.model, s.r.model.createData()
    flow = Flow(s.r, s.cam, s.traj)
    rng = np.random.default_rng(5)
    for _ in range(2):
        t = float(rng.uniform(0, 6))
        q = start(s, rng)
        dq = 0.3 * rng.standard_normal(s.r.nv)
        x, dx = flow.measure(q, dq)
        res = ctrl.step(t, **step_inputs(q, dq, x, dx, s.traj(t)))
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        C = pin.computeCoriolisMatrix(model, data, q, dq)
        g = pin.computeGeneralizedGravity(model, data, q)
        rigid = M @ res.ddq_r + C @ res.dq_r + g
        G = s.gains.matrices(s.r.nv, 2 * s.r.n_features, s.dyn.p, s.reg.m1, s.reg.m2)
        if law is InverseJacobianController:
            fb = -G.K @ res.s
        else:
            _, a_z, a_p = ctrl.split_estimates()
            J = im.J_star(s.reg.evaluate(q), x, s.traj(t)[0], a_z, a_p)
            fb = -J.T @ (G.K1 @ (J @ res.s))
        assert rel(res.command - fb, rigid) < 1e-9, (res.command - fb, rigid)


def test_energy_balance_with_exact_estimates_and_adaptation_off():
    """V1(t) - V1(0) + int s^T K s dt = 0 (Theorem 1 proof, Delta a_d = 0), continuous-time."""
    from visadapt.sim import simulate

    sc = paper_scenario()
    gains = Gains(alpha=10.0, K=40.0, Gamma_d=0.0, Gamma_z=0.0, Gamma_perp=0.0)
    ctrl = InverseJacobianController(sc.image, sc.dynamics, gains, a_z_hat=sc.a_z, a_zperp_hat=sc.a_zperp,
                                     a_d_hat=sc.a_d)
    dq0 = np.array([0.4, -0.3, 0.2])
    res = simulate(sc.robot, sc.camera, ctrl, sc.trajectory, sc.q0, dq0, duration=2.0, control_period=0.001,
                   integrator_step=0.0005, mode="continuous", torque_limits=False)
    assert res.status == "ok"
    model, data = sc.robot.model, sc.robot.model.createData()
    V1 = np.array([0.5 * s @ pin.crba(model, data, q) @ s for q, s in zip(res.q, res.s, strict=True)])
    power = np.einsum("ti,ti->t", res.s, res.s) * 40.0
    dissipated = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(res.t))])
    balance = V1 - V1[0] + dissipated
    assert V1[0] > 0.1 and dissipated[-1] > 0.5 * V1[0]
    assert np.abs(balance).max() < 1e-5 * V1[0]


def test_kinematic_scheme_returns_velocity_command_and_no_dynamics():
    sc = paper_scenario()
    ctrl = sc.controller("kinematic")
    assert isinstance(ctrl, KinematicController) and ctrl.command_kind == "velocity"
    x = sc.camera.project(sc.robot.feature_positions(sc.q0)).ravel()
    res = ctrl.step(0.0, **step_inputs(sc.q0, np.zeros(3), x, np.zeros(2), sc.trajectory(0.0)))
    assert res.ddq_r is None and res.rates.shape == (5,)
    np.testing.assert_allclose(res.command, res.dq_r)
    # eq. 22: J*^ dq_r = z_hat dx_r exactly (no damping in paper mode)
    _, a_z, a_p = ctrl.split_estimates()
    terms = sc.image.evaluate(sc.q0)
    J = im.J_star(terms, x, sc.trajectory(0.0)[0], a_z, a_p)
    dx_r = sc.trajectory(0.0)[1] - 10.0 * res.error
    np.testing.assert_allclose(J @ res.dq_r, np.repeat(res.z_hat, 2) * dx_r, rtol=1e-12)
    assert ctrl.split_estimates()[0] is None


def test_no_division_by_estimated_depth():
    """The laws stay finite when z_hat = 0 exactly (the paper's central point)."""
    sc = paper_scenario()
    ctrl = sc.controller("inverse-jacobian")
    terms = sc.image.evaluate(sc.q0)
    a_d, a_z, a_p = ctrl.split_estimates()
    # shift d_C^ so that z_hat(q0) = 0
    a_z = a_z.copy()
    a_z[2] -= im.depth(terms, a_z)[0]
    ctrl.set_estimates(np.concatenate([a_d, a_z, a_p]))
    x = sc.camera.project(sc.robot.feature_positions(sc.q0)).ravel()
    res = ctrl.step(0.0, **step_inputs(sc.q0, np.zeros(3), x, np.zeros(2), sc.trajectory(0.0)))
    assert abs(res.z_hat[0]) < 1e-12
    assert np.all(np.isfinite(res.command)) and np.all(np.isfinite(res.rates))


# -- validation ---------------------------------------------------------------------------------


def test_gain_validation():
    sc = paper_scenario()
    with pytest.raises(InvalidGain, match="'K': must be positive definite"):
        sc.controller("inverse-jacobian", gains=Gains(K=-1.0))
    with pytest.raises(InvalidGain, match="'alpha'"):
        sc.controller("inverse-jacobian", gains=Gains(alpha=0.0))
    with pytest.raises(InvalidGain, match="must be symmetric"):
        sc.controller("inverse-jacobian", gains=Gains(K=[[1, 2, 0], [0, 1, 0], [0, 0, 1]]))
    with pytest.raises(InvalidGain, match="expected 3 diagonal entries"):
        sc.controller("inverse-jacobian", gains=Gains(K=[1.0, 2.0]))
    with pytest.raises(InvalidGain, match="expected a scalar, 2 entries or 2x2"):
        sc.controller("transpose-jacobian", gains=Gains(K1=np.eye(3)))
    with pytest.raises(InvalidGain, match="positive semidefinite"):
        sc.controller("kinematic", gains=Gains(Gamma_z=-0.1))
    with pytest.raises(InvalidGain, match="NaN"):
        sc.controller("kinematic", gains=Gains(Gamma_perp=np.nan))
    # adaptation off is allowed
    sc.controller("kinematic", gains=Gains(Gamma_z=0.0, Gamma_perp=0.0))


def test_step_input_errors_and_strict_rank_mode():
    sc = paper_scenario()
    ctrl = sc.controller("inverse-jacobian")
    x = sc.camera.project(sc.robot.feature_positions(sc.q0)).ravel()
    xd = sc.trajectory(0.0)
    with pytest.raises(ShapeError, match="'dq' must have shape"):
        ctrl.step(0.0, **step_inputs(sc.q0, np.zeros(2), x, np.zeros(2), xd))
    with pytest.raises(ShapeError, match="'x' must have shape"):
        ctrl.step(0.0, **step_inputs(sc.q0, np.zeros(3), np.zeros(4), np.zeros(2), xd))
    with pytest.raises(NonFiniteInput, match="^'dq'"):
        ctrl.step(0.0, **step_inputs(sc.q0, np.array([np.nan, 0, 0]), x, np.zeros(2), xd))
    with pytest.raises(ShapeError, match="'a_z_hat'"):
        InverseJacobianController(sc.image, sc.dynamics, a_z_hat=[1.0], a_zperp_hat=sc.a_zperp_hat0,
                                  a_d_hat=sc.a_d_hat0)
    with pytest.raises(ShapeError, match="'dynamics'"):
        InverseJacobianController(sc.image, None, a_z_hat=sc.a_z_hat0, a_zperp_hat=sc.a_zperp_hat0)
    with pytest.raises(ShapeError, match="'estimates'"):
        ctrl.set_estimates(np.zeros(3))


@pytest.mark.parametrize("backend", BACKENDS)
def test_strict_rank_mode_raises_in_step_not_at_construction(backend):
    sc = paper_scenario()
    x = sc.camera.project(sc.robot.feature_positions(sc.q0)).ravel()
    xd = sc.trajectory(0.0)
    strict = sc.controller("inverse-jacobian", strict=True, rank_threshold=1e4, backend=backend)
    with pytest.raises(RankDeficientJacobian, match="sigma_min = .* < threshold 1e\\+04"):
        strict.step(0.0, **step_inputs(sc.q0, np.zeros(3), x, np.zeros(2), xd))
    lenient = sc.controller("inverse-jacobian", rank_threshold=1e4, backend=backend)
    assert lenient.step(0.0, **step_inputs(sc.q0, np.zeros(3), x, np.zeros(2), xd)).sigma_min < 1e4


def test_posture_option_keeps_the_task_and_damps_the_null_space_drift():
    """n > 2N: the minimum-norm reference drifts in the null space; the posture term cuts the
    drift and leaves J*^ dq_r = z_hat dx_r (so the closed loop eq. 27) unchanged."""
    from visadapt.experiments.scenarios.base import run
    from visadapt.experiments.scenarios.generic import arm_scenario

    r = robot("panda")
    sc = arm_scenario(r, duration=12.0, mode="paper", start_offset_px=0.0, control_period=0.002,
                      integrator_step=0.002)
    plain = run(sc, "kinematic")
    held = run(sc, "kinematic", controller_options={"posture_gain": 1.0, "q_rest": sc.q0})
    assert plain.status == held.status == "ok"
    drift_plain = np.abs(plain.q[-1] - plain.q[0]).max()
    drift_held = np.abs(held.q[-1] - held.q[0]).max()
    assert drift_held < 0.5 * drift_plain
    assert held.summary()["rms_error_last_5s_px"] < 1.0
    # the task equation, exactly, at some state
    ctrl = sc.controller("kinematic", posture_gain=1.0, q_rest=sc.q0)
    q = r.configuration(PANDA_READY + 0.2)
    x = sc.camera.project(r.feature_positions(q)).ravel()
    res = ctrl.step(0.5, **step_inputs(q, np.zeros(7), x, np.zeros(2), sc.trajectory(0.5)))
    _, a_z, a_p = ctrl.split_estimates()
    terms = sc.image.evaluate(q)
    J = im.J_star(terms, x, sc.trajectory(0.5)[0], a_z, a_p)
    dx_r = sc.trajectory(0.5)[1] - sc.gains.alpha * res.error
    np.testing.assert_allclose(J @ res.dq_r, np.repeat(res.z_hat, 2) * dx_r, rtol=1e-10, atol=1e-9)
    with pytest.raises(InvalidGain, match="posture_gain"):
        sc.controller("kinematic", posture_gain=-1.0)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("law", LAWS, ids=lambda c: c.name)
def test_eq23_is_exact_with_the_least_squares_reference_on_a_rank_deficient_stack(law, backend):
    """Four marker corners on the Panda: J*^ is 8 x 7 of rank 6 (exactly: one rigid twist), so
    eq. 22's Gram matrix is singular. The least-squares reference J*^T (J*^ J*^T + lambda^2 I)^-1
    (lambda = sigma_1 / damping_cond) is smooth, and eq. 23's formula, lambda's rate included,
    is its exact derivative along the closed-loop flow; the reference is the damped
    least-squares solution (its normal equations)."""
    square = [[0.06, 0.06, 0.1], [-0.06, 0.06, 0.1], [-0.06, -0.06, 0.1], [0.06, -0.06, 0.1]]
    r = robot("panda").with_features(square)
    cam = camera_for(r)
    reg = ImageRegressor(r, P.camera_generic(), P.kinematics_generic(r))
    dyn = DynamicRegressor(r.model)
    rng = np.random.default_rng(3)
    a_z, a_p = reg.coordinates(cam.perturbed(rng), P.robot_translations(r) * 1.1)
    q = r.configuration(PANDA_READY + 0.1 * rng.standard_normal(7))
    traj = circle(4, cam.project(r.feature_positions(q)).ravel() + 5.0)
    gains = Gains(alpha=5.0, K=10.0, K1=1e-6, Gamma_d=1.0, Gamma_z=1e-3, Gamma_perp=1e-2)
    ctrl = law(reg, dyn, gains, a_z_hat=a_z, a_zperp_hat=a_p,
               a_d_hat=0.5 * dyn.true_parameters(r.model), backend=backend,
               robust=Robustness(least_squares=True))
    flow = Flow(r, cam, traj)
    dq = 0.3 * rng.standard_normal(7)
    x, dx = flow.measure(q, dq)
    ctrl.start(0.0, q=q, x=x, x_d=traj(0.0)[0])
    _, a_zh, a_ph = ctrl.split_estimates()
    J = im.J_star(reg.evaluate(q), x, traj(0.7)[0], a_zh, a_ph)
    sv = np.linalg.svd(J, compute_uv=False)
    assert J.shape == (8, 7) and sv[-1] < 1e-9 * sv[0] < sv[-2]  # rank 6, exactly
    res, plus, minus, fd = flow_difference(ctrl, flow, traj, 0.7, q, dq)
    assert np.all(np.isfinite(res.ddq_r)) and np.abs(res.ddq_r).max() > 1e-3
    assert rel(res.ddq_r, fd) < EQ23_TOL, (rel(res.ddq_r, fd), res.ddq_r, fd)
    w = np.repeat(res.z_hat, 2) * (traj(0.7)[1] - gains.alpha * (x - traj(0.7)[0]))
    # the truncated, damped SVD inverse (independently), lambda = sigma_1 / damping_cond, and the
    # damped least-squares normal equations (J^T J + lambda^2 I) dq_r = J^T w
    rb = Robustness(least_squares=True)
    assert rel(res.dq_r, least_squares_inverse(J, 1e-9, rb.ls_damping)[0] @ w) < 1e-9
    lam = rb.ls_damping * sv[0]
    assert rel((J.T @ J + lam**2 * np.eye(7)) @ res.dq_r, J.T @ w) < 1e-9
