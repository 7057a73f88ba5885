"""Switching-sigma leakage (visadapt.adaptation.leakage): zero inside the radius, active outside,
V-dot <= 0 whenever the truth is within the radius, and radii that hold the truth."""

from __future__ import annotations

import numpy as np
import pytest

from visadapt.adaptation.leakage import add_switching_leak, leak_radius, switching_factor
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.model.robot import load_robot


def test_switching_factor_is_zero_inside_linear_then_one():
    assert [switching_factor(r) for r in (0.0, 0.5, 1.0)] == [0.0, 0.0, 0.0]
    assert switching_factor(1.25) == pytest.approx(0.25)
    assert switching_factor(2.0) == 1.0 and switching_factor(7.0) == 1.0
    eps = 1e-9  # continuous at both corners
    assert abs(switching_factor(1.0 + eps)) < 1e-8 and abs(switching_factor(2.0 - eps) - 1.0) < 1e-8


def _setup(seed=0, m=6):
    rng = np.random.default_rng(seed)
    Gamma = np.diag(rng.uniform(0.1, 10.0, m))
    a0 = rng.normal(size=m)
    return rng, Gamma, a0


def _norm(e, Gamma):
    return float(np.sqrt(np.sum(e * e / np.diag(Gamma))))


def test_no_leak_inside_the_radius_and_the_full_leak_beyond_twice_it():
    rng, Gamma, a0 = _setup()
    radius = 2.0
    inside = a0 + rng.normal(size=a0.size)
    inside = a0 + (inside - a0) * (0.99 * radius / _norm(inside - a0, Gamma))
    out = rng.normal(size=a0.size)
    before = out.copy()
    assert add_switching_leak(out, inside, a0, Gamma, radius, 3.0) == 0.0
    assert np.array_equal(out, before)  # the published rate, bit for bit
    far = a0 + (inside - a0) * 3.0  # |e| = 2.97 radius: sigma_s = sigma0
    out = before.copy()
    assert add_switching_leak(out, far, a0, Gamma, radius, 3.0) == 3.0
    np.testing.assert_allclose(out, before - 3.0 * (far - a0), rtol=1e-14)
    out = before.copy()
    assert add_switching_leak(out, far, a0, Gamma, 0.0, 3.0) == 0.0  # no set: off
    assert np.array_equal(out, before)


def test_the_leak_never_increases_v_when_the_truth_is_within_the_radius():
    """V = 1/2 Da^T Gamma^-1 Da gains -sigma_s Da^T Gamma^-1 (a - a0) <= 0 (to 1e-9)."""
    rng, Gamma, a0 = _setup(1)
    radius = 1.5
    for _ in range(500):
        d = rng.normal(size=a0.size)
        truth = a0 + d * (radius * rng.uniform() / _norm(d, Gamma))
        a = a0 + rng.normal(size=a0.size) * rng.uniform(0.1, 5.0)
        leak = np.zeros(a0.size)
        add_switching_leak(leak, a, a0, Gamma, radius, 2.0)
        dv = (a - truth) @ (leak / np.diag(Gamma))
        assert dv <= 1e-9 * max(1.0, abs(dv))


def test_the_leak_can_increase_v_when_the_radius_is_too_small_for_the_truth():
    """The condition is needed: a truth outside the radius is pulled away from."""
    _, Gamma, a0 = _setup(2)
    truth = a0 + 10.0
    a = a0 + 9.0  # between a0 and the truth, beyond twice the radius
    leak = np.zeros(a0.size)
    add_switching_leak(leak, a, a0, Gamma, 0.1, 1.0)
    assert (a - truth) @ (leak / np.diag(Gamma)) > 0.0


def test_controller_radii_hold_the_truth_kinematic_and_dynamic():
    sc = arm_scenario(load_robot("panda"), duration=5.0)
    ctrl = sc.controller("inverse-jacobian", backend="numpy")
    gm = ctrl.gain_matrices
    sigma0, r_z, r_p = ctrl.leak_kinematic
    assert sigma0 == gm.alpha
    assert _norm(sc.a_z - sc.a_z_hat0, gm.Gamma_z) <= r_z
    assert _norm(sc.a_zperp - sc.a_zperp_hat0, gm.Gamma_perp) <= r_p
    s_d, r_d = ctrl.leak_dynamic
    assert s_d == gm.alpha and _norm(sc.a_d - sc.a_d_hat0, gm.Gamma_d) <= r_d
    box = sc.parameter_set
    assert leak_radius(box.lo_z, box.hi_z, sc.a_z_hat0, gm.Gamma_z) == r_z


def test_the_leakage_switch_turns_it_off():
    from dataclasses import replace

    sc = arm_scenario(load_robot("panda"), duration=5.0)
    ctrl = sc.controller("inverse-jacobian", backend="numpy", robust=replace(sc.robust, leakage=False))
    assert ctrl.leak_kinematic == (0.0, 0.0, 0.0) and ctrl.leak_dynamic == (0.0, 0.0)
