"""The joint-limit term of robust mode (visadapt.laws.joint_limits): the velocity is the
negative gradient of its criterion and its rate the derivative along dq (finite differences),
it is bounded, it lies in the null space of J*^ (the image task untouched), it vanishes for a
square J*^, and it keeps a Panda inside its limits where the published reference leaves them."""

from dataclasses import replace

import numpy as np
import pytest

from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.generic import arm_scenario, default_camera, home_configuration
from visadapt.experiments.scenarios.points import feature_points
from visadapt.laws import Robustness
from visadapt.laws.joint_limits import limit_criterion, limit_velocity
from visadapt.laws.state import Measurement, Reference
from visadapt.model.robot import load_robot
from visadapt.runtime.trajectories import Constant

BAND, RATE = 0.1, 10.0  # the default band, the scenarios' alpha [1/s]


@pytest.fixture(scope="module")
def panda():
    arm = load_robot("panda")
    return arm, arm_scenario(arm, duration=5.0)


def _configurations(lo, hi, seed, count=6):
    """Seeded configurations, half of them with every joint inside its limit bands."""
    rng = np.random.default_rng(seed)
    r = hi - lo
    out = []
    for i in range(count):
        if i % 2:
            side = rng.integers(0, 2, lo.size)
            out.append(np.where(side, hi - rng.uniform(0, BAND, lo.size) * r,
                                lo + rng.uniform(0, BAND, lo.size) * r))
        else:
            out.append(rng.uniform(lo, hi))
    return out


def test_velocity_is_the_criterion_gradient_and_its_rate_the_derivative(panda):
    ns = panda[1].controller("kinematic", backend="numpy").null_space
    lo, hi, h = ns.lo, ns.hi, 1e-6
    rng = np.random.default_rng(5)
    acting = 0
    for q in _configurations(lo, hi, 1):
        dq = rng.standard_normal(q.size)
        nu, dnu = limit_velocity(q, dq, lo, hi, BAND, RATE)
        grad = np.array([(limit_criterion(q + h * e, lo, hi, BAND, RATE)
                          - limit_criterion(q - h * e, lo, hi, BAND, RATE)) / (2 * h)
                         for e in np.eye(q.size)])
        ahead, _ = limit_velocity(q + h * dq, dq, lo, hi, BAND, RATE)
        behind, _ = limit_velocity(q - h * dq, dq, lo, hi, BAND, RATE)
        assert np.allclose(nu, -grad, atol=1e-7)
        assert np.allclose(dnu, (ahead - behind) / (2 * h), atol=1e-6)
        assert np.all(np.abs(nu) <= RATE * BAND * (hi - lo) + 1e-12)  # saturated
        acting += np.count_nonzero(nu)
    assert acting > 10
    middle = 0.5 * (lo + hi)
    assert not np.any(limit_velocity(middle, np.ones(lo.size), lo, hi, BAND, RATE)[0])


def _step(ctrl, q, dq, x):
    st = ctrl.begin(0.0, q=q, x=x, x_d=x + 2.0)
    m = Measurement(1.0, q, dq, x, np.zeros(x.size))
    return ctrl.step(st, m, Reference(x + 2.0, np.full(x.size, 3.0), np.zeros(x.size)))


@pytest.mark.parametrize("law", ["kinematic", "inverse-jacobian"])
def test_the_term_lies_in_the_null_space_of_the_estimated_jacobian(panda, law):
    """J*^ (dq_r with the term - dq_r without) = 0 to 1e-9 of |J*^| |nu| on seeded
    configurations in the limit bands (undamped), and the term is not zero there."""
    arm, sc = panda
    on = sc.controller(law, backend="numpy")
    off = sc.controller(law, robust=replace(sc.robust, limit_band=0.0), backend="numpy")
    assert on.null_space.limits and not off.null_space.active
    assert on.null_space.rate == on.gains.alpha == RATE
    rng = np.random.default_rng(2)
    for q in _configurations(on.null_space.lo, on.null_space.hi, 7)[1::2]:
        x = sc.camera.project(arm.feature_positions(q), check=False).ravel()
        dq = 0.1 * rng.standard_normal(arm.model.nv)
        a, b = _step(on, q, dq, x), _step(off, q, dq, x)
        assert not a.damped
        term = a.dq_r - b.dq_r
        nu = limit_velocity(q, dq, on.null_space.lo, on.null_space.hi, BAND, RATE)[0]
        assert np.linalg.norm(term) > 1e-3 * np.linalg.norm(nu) > 0
        assert np.linalg.norm(a.J_hat @ term) <= 1e-9 * np.linalg.norm(a.J_hat) * np.linalg.norm(nu)
    x0 = sc.camera.project(arm.feature_positions(sc.q0), check=False).ravel()
    assert not on.null_space.acting(sc.q0)  # the middle of every range: skipped, bit for bit
    a, b = _step(on, sc.q0, np.full(arm.model.nv, 0.1), x0), _step(off, sc.q0, np.full(arm.model.nv, 0.1), x0)
    assert np.array_equal(a.command, b.command) and np.array_equal(a.rates, b.rates)


@pytest.mark.slow
def test_with_a_square_jacobian_the_term_vanishes():
    """n = 2N (UR5, three points): no null space, so the projected term is zero and the
    reference is the published one (the limits are then not defended). Undamped: the
    condition-number bound, which damps this J*^ on purpose, off."""
    arm = load_robot("ur5", features=feature_points("3"))
    q0 = home_configuration(arm, 0)
    x0 = default_camera(arm, q0).project(arm.feature_positions(q0)).ravel()
    # a target held near the start image: the default rigid-motion image costs a second
    sc = arm_scenario(arm, duration=5.0, trajectory=Constant(x0 + 5.0))
    rb = replace(sc.robust, damping_cond=0.0)
    on = sc.controller("kinematic", robust=rb, backend="numpy")
    off = sc.controller("kinematic", robust=replace(rb, limit_band=0.0), backend="numpy")
    assert 2 * on.N == on.n and on.null_space.limits
    lo, hi = on.null_space.lo, on.null_space.hi
    q = np.where(np.arange(lo.size) % 2, hi - 0.02 * (hi - lo), lo + 0.02 * (hi - lo))
    q = 0.5 * (q + sc.q0)  # near the start pose, a few joints in their bands
    q[0] = hi[0] - 0.02 * (hi[0] - lo[0])
    x = sc.camera.project(arm.feature_positions(q), check=False).ravel()
    dq = np.full(arm.model.nv, 0.05)
    assert np.any(limit_velocity(q, dq, lo, hi, BAND, RATE)[0])
    a, b = _step(on, q, dq, x), _step(off, q, dq, x)
    assert not a.damped
    assert np.linalg.norm(a.dq_r - b.dq_r) <= 1e-9 * max(np.linalg.norm(b.dq_r), 1.0)


def test_robustness_validates_the_limit_options():
    from visadapt.errors import InvalidGain
    for bad in ({"limit_band": 0.5}, {"limit_band": -0.1}, {"limit_band": float("nan")}):
        with pytest.raises(InvalidGain):
            Robustness(**bad)


@pytest.mark.slow
def test_a_panda_started_in_a_limit_band_stays_inside():
    """Kinematic law, the default circle, joint 2 started 0.06 rad (1.8 % of its range) from
    its lower limit: the published reference takes it past the limit within 10 s; with the
    term it stays inside, no nearer than it started, and the tracking is unchanged."""
    arm = load_robot("panda")
    sc = arm_scenario(arm, duration=10.0)
    q0 = sc.q0.copy()
    q0[1] = -1.70
    lo = arm.model.lowerPositionLimit
    out = {}
    for band in (0.0, BAND):
        s = arm_scenario(arm, duration=10.0, q0=q0)
        r = run(s.with_(robust=replace(s.robust, limit_band=band)), "kinematic")
        out[band] = (int(r.joint_limit_violation.sum()), float(np.min(r.q[:, 1] - lo[1])),
                     r.summary()["rms_error_last_5s_px"])
    assert out[0.0][0] > 100 and out[0.0][1] < 0
    assert out[BAND][0] == 0 and out[BAND][1] >= 0.9 * (q0[1] - lo[1])
    assert out[BAND][2] < 1.1 * out[0.0][2]
