"""Switching-sigma leakage (visadapt.adaptation.leakage): zero inside the set, active outside,
V-dot <= 0 whenever the truth is in the set, and sets that hold the truth."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from visadapt.adaptation.leakage import _add_switching_leak_loops, add_switching_leak, leak_set, switching_factor
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.experiments.scenarios.paper import paper_scenario
from visadapt.model.robot import load_robot


def test_switching_factor_is_zero_inside_linear_then_one():
    assert [switching_factor(r) for r in (0.0, 0.5, 1.0)] == [0.0, 0.0, 0.0]
    assert switching_factor(1.25) == pytest.approx(0.25)
    assert switching_factor(2.0) == 1.0 and switching_factor(7.0) == 1.0
    eps = 1e-9  # continuous at both corners
    assert abs(switching_factor(1.0 + eps)) < 1e-8 and abs(switching_factor(2.0 - eps) - 1.0) < 1e-8


def _box(seed=0, m=6):
    rng = np.random.default_rng(seed)
    lo = rng.normal(size=m)
    return rng, lo, lo + rng.uniform(0.5, 2.0, m)


def test_no_leak_inside_the_set_and_the_full_leak_beyond_twice_it():
    rng, lo, hi = _box()
    s = leak_set(lo, hi)
    inside = lo + (hi - lo) * rng.uniform(size=lo.size)
    out = rng.normal(size=lo.size)
    before = out.copy()
    assert add_switching_leak(out, inside, s, 3.0) == 0.0
    assert np.array_equal(out, before)  # the published rate, bit for bit
    far = s[0] + 3.0 * s[1] * np.sign(rng.normal(size=lo.size))  # every |e_i| = 3 r_i
    out = before.copy()
    assert add_switching_leak(out, far, s, 3.0) == 3.0
    np.testing.assert_allclose(out, before - 3.0 * (far - s[0]), rtol=1e-14)
    one = inside.copy()
    one[2] = hi[2] + 0.25 * (hi[2] - lo[2])  # one coordinate out: |e| = 1.5 r, halfway to 2 r
    out = before.copy()
    assert add_switching_leak(out, one, s, 2.0) == pytest.approx(1.0)
    assert np.array_equal(np.delete(out, 2), np.delete(before, 2))  # only that one leaks
    out = before.copy()
    assert add_switching_leak(out, far, s, 0.0) == 0.0 and np.array_equal(out, before)  # off
    out = before.copy()  # no set (infinite half-widths): no leak
    assert add_switching_leak(out, far, np.stack([s[0], np.full(lo.size, np.inf)]), 3.0) == 0.0
    assert np.array_equal(out, before)


def test_the_leak_never_increases_v_when_the_truth_is_in_the_set():
    """V = 1/2 Da^T Gamma^-1 Da gains sum_i Da_i leak_i / Gamma_ii <= 0 (to 1e-9), diagonal Gamma."""
    rng, lo, hi = _box(1)
    s = leak_set(lo, hi)
    g = rng.uniform(0.1, 10.0, lo.size)
    for _ in range(500):
        truth = lo + (hi - lo) * rng.uniform(size=lo.size)
        a = s[0] + s[1] * rng.normal(size=lo.size) * rng.uniform(0.1, 5.0)
        leak = np.zeros(lo.size)
        add_switching_leak(leak, a, s, 2.0)
        dv = np.sum((a - truth) * leak / g)
        assert dv <= 1e-9 * max(1.0, abs(dv))


def test_the_leak_can_increase_v_when_the_truth_is_outside_the_set():
    """The condition is needed: a truth outside the set is pulled away from."""
    _, lo, hi = _box(2)
    s = leak_set(lo, hi)
    truth = hi + 10.0 * (hi - lo)
    a = hi + 5.0 * (hi - lo)  # between the set and the truth, beyond twice the set
    leak = np.zeros(lo.size)
    add_switching_leak(leak, a, s, 1.0)
    assert np.sum((a - truth) * leak) > 0.0


@pytest.mark.parametrize("case", ["panda", "paper"])
def test_controller_sets_hold_the_truth_kinematic_and_dynamic(case):
    if case == "panda":
        sc = arm_scenario(load_robot("panda"), duration=5.0)
    else:  # the paper's user coordinates: bounded through T^+ (pi - pi0); no declared box
        sc = paper_scenario(duration=5.0).with_(mode="robust")
    ctrl = sc.controller("inverse-jacobian", backend="numpy")
    assert ctrl.leak_rate == ctrl.gain_matrices.alpha
    for s, truth in zip(ctrl.leak_sets, (sc.a_d, sc.a_z, sc.a_zperp), strict=True):
        assert np.all(np.abs(truth - s[0]) <= s[1])
    assert np.all(np.isfinite(ctrl.leak_sets[0][1]))  # a bound on every dynamic estimate
    if case == "panda":
        box = sc.parameter_set
        np.testing.assert_allclose(ctrl.leak_sets[1], leak_set(box.lo_z, box.hi_z))
        # the dynamic set is the body-scale box the estimates are projected onto
        # (visadapt.adaptation.inertial_set): it holds the truth, a few thousandths of the
        # physical bounds wide
        lo, hi = ctrl._project.dynamic_box
        np.testing.assert_allclose(ctrl.leak_sets[0], leak_set(lo, hi))
        assert np.median((hi - lo) / (2 * ctrl.dynamics.physical_bounds())) < 0.02
    else:
        assert np.all(np.isinf(ctrl.leak_sets[1][1]))  # no declared box: no kinematic leak


def test_the_leakage_switch_turns_it_off():
    sc = arm_scenario(load_robot("panda"), duration=5.0)
    ctrl = sc.controller("inverse-jacobian", backend="numpy", robust=replace(sc.robust, leakage=False))
    assert ctrl.leak_rate == 0.0 and np.all(np.isinf(ctrl.leak_sets[0][1]))


def test_the_array_form_is_the_loop_form_bit_for_bit():
    """The numpy backend's array form of the leak and the compiled backend's loop form (run
    here as Python) give the same rates and the same largest sigma, edges included: zero,
    infinite and NaN half-widths, NaN estimates, points exactly on the set's border."""
    rng = np.random.default_rng(3)
    m = 40
    a = rng.normal(scale=3.0, size=m)
    a[:3] = [np.nan, 0.5, -0.5]
    centre, half = rng.normal(size=m), rng.uniform(0.0, 2.0, m)
    half[3:8] = [0.0, np.inf, np.nan, 0.5, 0.0]
    a[6], centre[6] = 1.5, 1.0  # on the border: |e| = r
    a[7] = centre[7]  # r = 0, e = 0: inside
    leak = np.ascontiguousarray(np.stack([centre, half]))
    for sigma0 in (0.0, 0.7, 3.0):
        rates = rng.normal(size=m)
        got, want = rates.copy(), rates.copy()
        top = add_switching_leak(got, a, leak, sigma0)
        assert top == _add_switching_leak_loops(want, a, leak, sigma0)
        np.testing.assert_array_equal(got, want)
        assert sigma0 == 0.0 or not np.array_equal(got, rates)  # it leaked somewhere
    inside, box = rates.copy(), leak_set(centre - 1.0, centre + 1.0)
    assert add_switching_leak(inside, centre, box, 1.0) == 0.0 and np.array_equal(inside, rates)
