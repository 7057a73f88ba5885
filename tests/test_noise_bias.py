"""Image noise without drift. The noise's bias on the kinematic rates
(visadapt.laws.noise_bias, opt-in): the formula the law subtracts against a seeded
Monte-Carlo average of the published rate at a fixed state. The noise dead zone (on by
default, one point included): the depth drift it removes at a held set-point."""

from dataclasses import replace

import numpy as np
import pytest

from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.laws import Robustness
from visadapt.laws.state import Measurement, Reference
from visadapt.model.robot import load_robot
from visadapt.runtime.trajectories import Constant
from visadapt.sim.sensors import SensorModel

SIGMA = 0.5  # px per coordinate
#: every other robust-mode measure off, so the rates are the published ones (minus the bias)
BARE = Robustness(ramp_tau=0.0, guard_rel=0.0, noise_dead_zone=0.0, limit_band=0.0,
                  damping_rel=1e-6, damping_cond=0.0, noise_bias=True)


@pytest.fixture(scope="module")
def panda():
    arm = load_robot("panda")
    return arm, arm_scenario(arm, duration=5.0)


def _fixed_state(panda, law):
    """A controller of ``law`` (numpy backend) and a seeded state off the trajectory: a
    moving reference, an image error, a joint velocity."""
    arm, sc = panda
    ctrl = sc.controller(law, robust=BARE, backend="numpy")
    rng = np.random.default_rng(3)
    q = sc.q0 + 0.05 * rng.standard_normal(arm.model.nq)
    dq = 0.1 * rng.standard_normal(arm.model.nv)
    x = sc.camera.project(arm.feature_positions(q), check=False).ravel()
    ref = Reference(x + np.array([3.0, -2.0]), np.array([5.0, 1.0]), np.zeros(2))
    state = ctrl.begin(0.0, q=q, x=x, x_d=ref.x_d)

    def rates(st, xm):
        m = Measurement(1.0, q, dq, xm, np.zeros(2))
        return ctrl.step(st, m, ref).rates[ctrl._sl_kin].copy()

    return ctrl, state, x, rates, rng


@pytest.mark.slow
@pytest.mark.parametrize("law, pairs", [("kinematic", 600), ("transpose-jacobian", 300)])
def test_the_bias_the_law_removes_is_the_monte_carlo_mean_of_the_noise(panda, law, pairs):
    """E[R(x + n)] - R(x) by Monte Carlo (antithetic pairs n, -n: the odd orders cancel
    exactly, the rest converges as 1/sqrt(pairs)) equals the bias the law subtracts within
    8 %, and the corrected rate's mean is R(x) to the same tolerance. Eq. 39 (xi = dq_r)
    carries a bias in a_perp through the reference; eqs. 37-38 (xi = dq) none there."""
    ctrl, state, x, rates, rng = _fixed_state(panda, law)
    noisy = state.with_image_noise(SIGMA)
    r0 = rates(state, x)
    bias = r0 - rates(noisy, x)  # what the law subtracts at sigma = 0.5 px
    plain, corrected = np.zeros_like(r0), np.zeros_like(r0)
    for _ in range(pairs):
        n = SIGMA * rng.standard_normal(x.size)
        plain += 0.5 * (rates(state, x + n) + rates(state, x - n))
        corrected += 0.5 * (rates(noisy, x + n) + rates(noisy, x - n))
    mc = plain / pairs - r0
    assert np.linalg.norm(mc) > 1e-3  # a bias to remove
    assert np.linalg.norm(bias - mc) < 0.08 * np.linalg.norm(mc)
    assert np.linalg.norm(corrected / pairs - r0) < 0.08 * np.linalg.norm(mc)
    perp = bias[ctrl.m1:]
    if law == "transpose-jacobian":
        assert np.linalg.norm(perp) < 1e-9 * np.linalg.norm(bias)
    else:
        assert np.linalg.norm(perp) > 0.5 * np.linalg.norm(bias)


def test_no_noise_estimate_or_paper_mode_means_no_correction(panda):
    """sigma = 0 (or no observer estimate) changes nothing, nor does the noise estimate in
    paper mode or with ``noise_bias=False``."""
    ctrl, state, x, rates, _ = _fixed_state(panda, "kinematic")
    assert np.array_equal(rates(state, x), rates(state.with_image_noise(0.0), x))
    off = panda[1].controller("kinematic", robust=replace(BARE, noise_bias=False), backend="numpy")
    paper = panda[1].controller("kinematic", robust=None, backend="numpy")
    for c in (off, paper):
        st = c.begin(0.0, q=panda[1].q0, x=x, x_d=x + 1.0)
        m = Measurement(1.0, panda[1].q0, np.zeros(7), x, np.zeros(2))
        ref = Reference(x + 1.0, np.zeros(2), np.zeros(2))
        assert np.array_equal(c.step(st, m, ref).rates, c.step(st.with_image_noise(SIGMA), m, ref).rates)


def _held_depths(zone: float, duration: float = 10.0):
    """Depth estimate z_hat (T,) [m] and t of the Panda's kinematic law holding a set-point
    20 px from its start image, 30 Hz, one frame late, 0.5 px noise (seeded)."""
    arm = load_robot("panda")
    sc = arm_scenario(arm, duration=duration)
    x0 = sc.camera.project(arm.feature_positions(sc.q0), check=False).ravel()
    sc = arm_scenario(arm, duration=duration, trajectory=Constant(x0 + np.array([20.0, 0.0])))
    # the dead zone alone: the declared parameter box would stop the drift at its bound too
    sc = sc.with_(robust=replace(sc.robust, noise_dead_zone=zone), parameter_set=None)
    res = run(sc, "kinematic", sensors=SensorModel(noise_px=SIGMA, frame_period=1 / 30,
                                                    latency_frames=1))
    assert res.status == "ok"
    return res.t, res.z_hat[:, 0]


@pytest.mark.slow
def test_the_noise_dead_zone_removes_the_depth_drift_of_a_held_set_point():
    """One point (where the dead zone used to be off): without it the depth estimate climbs
    steadily (the bias -alpha 2 sigma^2 per point of Y_z^T Delta x); with it, it holds. The
    drift rate over 3-10 s, least squares."""
    rates = {}
    for zone in (0.0, Robustness().noise_dead_zone):
        t, z = _held_depths(zone)
        w = t >= 3.0
        rates[zone] = np.polyfit(t[w], z[w], 1)[0]  # m/s
    plain, held = rates[0.0], rates[Robustness().noise_dead_zone]
    assert plain > 0.02  # m/s: the drift (about 0.04 m/s measured)
    assert abs(held) < 0.1 * plain
