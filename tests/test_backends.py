"""The two backends of the law kernels agree, and so do the two routes of the kinematics.

``Controller(..., backend="numpy")`` runs the kernels of :mod:`visadapt.laws.law` as
plain numpy, ``backend="numba"`` the same source compiled (:mod:`visadapt._numerics.jit`). They must
give the same command, estimate rates, reference velocity and acceleration, sigma_min and
diagnostics to rounding (``TOL`` relative to each field's scale) for every law on every
case below: paper and robust mode, the paper arm (paper coordinates, user dynamic
coordinates with split gravity), the Panda with 1 and 3 points, the UR5, the Kinova
(continuous joints: nq = 9 != nv = 6), user dynamic coordinates with a known offset
pi0 != 0, and each robust measure active (damping, rank guard, switching leakage) and the
posture option. Robots whose kinematics are not a plain serial chain take the non-fused
route (``KinematicRegressor.fused_available()`` False); forcing that route on a serial arm
must give the fused route's step.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import step_inputs, user_offset_dynamics

from visadapt._numerics import jit as _jit
from visadapt.adaptation.parameter_sets import KinematicBox
from visadapt.camera.features import FeatureMeasurement
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.experiments.scenarios.paper import paper_scenario
from visadapt.laws import CONTROLLERS, Robustness
from visadapt.model.robot import load_robot
from visadapt.regressors import unknowns as P
from visadapt.regressors.image import ImageRegressor

pytestmark = pytest.mark.skipif(not _jit.numba_available(),
                                reason="the numba backend needs the 'fast' extra")

LAWS = tuple(CONTROLLERS)
BACKENDS = ("numpy", "numba")
FIELDS = ("command", "rates", "ddq_r", "dq_r", "sigma_min", "error", "z_hat", "s", "damped")
#: numpy vs numba: the same arithmetic, only the order of floating-point operations differs
TOL = 1e-11
#: fused vs non-fused kinematics: two formulas for the same quantities
ROUTE_TOL = 1e-9

PANDA_3PT = [[0.0, 0.0, 0.1], [0.15, 0.0, 0.05], [0.0, 0.15, 0.0]]


@pytest.fixture(scope="module")
def cases():
    panda = load_robot("panda", features=[[0.0, 0.0, 0.1]])
    ur5 = arm_scenario(load_robot("ur5"))
    dyn, a_true = user_offset_dynamics(ur5.robot)
    return {
        "paper": paper_scenario(),
        "panda": arm_scenario(panda),
        "panda-3pt": arm_scenario(panda.with_features(PANDA_3PT)),
        "ur5": ur5,
        "kinova": arm_scenario(load_robot("kinova")),
        "ur5-user-pi0": ur5.with_(dynamics=dyn, a_d=a_true, a_d_hat0=0.5 * a_true),
    }


def states(sc, n=3, seed=0):
    """``(t, step inputs, estimates)`` near the scenario's start: perturbed q, a random joint
    velocity, the true image point plus 1 px noise, estimates 10 % off the initial ones."""
    rng = np.random.default_rng(seed)
    meas = FeatureMeasurement(sc.robot, sc.camera)
    r = sc.robot
    est0 = sc.controller(LAWS[0], backend="numpy").initial_estimates  # [a_d, a_z, a_perp]
    for _ in range(n):
        t = float(rng.uniform(0.1, 5.0))
        q = r.configuration(r.angles(sc.q0) + 0.05 * rng.standard_normal(r.nv))
        dq = 0.3 * rng.standard_normal(r.nv)
        x, dx, _ = meas(q, dq)
        x = x + rng.standard_normal(x.size)
        yield t, step_inputs(q, dq, x, dx, sc.trajectory(t)), est0 * (1 + 0.1 * rng.standard_normal(est0.size))


def _estimates_for(ctrl, est):
    """The law's part of the stacked [a_d, a_z, a_perp] (the kinematic law has no a_d)."""
    return est if ctrl.uses_dynamics else est[est.size - ctrl.estimates.size:]


def compare(a, b, tol=TOL):
    for f in FIELDS:
        u, v = getattr(a, f), getattr(b, f)
        if u is None or isinstance(u, bool | np.bool_):
            assert u == v, f
            continue
        u, v = np.asarray(u, float), np.asarray(v, float)
        assert u.shape == v.shape, f
        assert np.all(np.isfinite(u)), f
        scale = max(np.abs(u).max(initial=0.0), np.abs(v).max(initial=0.0), 1e-300)
        err = np.abs(u - v).max(initial=0.0) / scale
        assert err < tol, (f, err)


def run_pair(sc, law, n=3, seed=0, tol=TOL, **options):
    """Step a numpy and a numba controller (started alike) on :func:`states`; compares every
    result and returns the numpy ones."""
    ctrls = [sc.controller(law, backend=b, **options) for b in BACKENDS]
    assert [c.backend for c in ctrls] == list(BACKENDS)
    x0 = FeatureMeasurement(sc.robot, sc.camera)(sc.q0, np.zeros(sc.robot.nv))[0]
    for c in ctrls:
        c.start(0.0, q=sc.q0, x=x0, x_d=sc.trajectory(0.0)[0])
    if ctrls[0].thresholds is not None:
        np.testing.assert_allclose(ctrls[0].thresholds, ctrls[1].thresholds, rtol=1e-12)
    out = []
    for t, inputs, est in states(sc, n, seed):
        res = []
        for c in ctrls:
            c.set_estimates(_estimates_for(c, est))
            res.append(c.step(t, **inputs))
        compare(*res, tol=tol)
        out.append(res[0])
    return out


def sigmas(sc, law, n=3, seed=0):
    """sigma_min(J*^) of :func:`states` (paper mode: no measure changes it)."""
    ctrl = sc.controller(law, backend="numpy", robust=None)
    out = []
    for t, inputs, est in states(sc, n, seed):
        ctrl.set_estimates(_estimates_for(ctrl, est))
        out.append(ctrl.step(t, **inputs).sigma_min)
    return np.array(out)


@pytest.mark.parametrize("mode", ["paper", "robust"])
@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("name", ["paper", "panda", "panda-3pt", "ur5", "kinova", "ur5-user-pi0"])
def test_backends_agree(cases, name, law, mode):
    sc = cases[name]
    rb = None if mode == "paper" else (sc.robust or Robustness())
    results = run_pair(sc, law, robust=rb)
    if mode == "paper":
        assert not any(r.damped for r in results)


def test_the_cases_are_what_they_claim(cases):
    assert cases["paper"].dynamics.coordinates == "user" and cases["paper"].dynamics.split_gravity
    kinova = cases["kinova"].robot
    assert (kinova.model.nq, kinova.model.nv) == (9, 6)
    assert cases["ur5-user-pi0"].dynamics.has_offset
    assert cases["panda-3pt"].robot.n_features == 3
    for sc in cases.values():
        assert sc.image.kin.fused_available()


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("name", ["paper", "panda", "kinova", "ur5-user-pi0"])
def test_backends_agree_with_the_damping_active(cases, name, law):
    """sigma below the damping threshold (1.5 sigma; lambda(0) the threshold): lambda ~ 0.46
    sigma, and its rate enters eq. 23."""
    sc = cases[name]
    rb = Robustness(damping_sigma=1.5 * sigmas(sc, law).max())
    results = run_pair(sc, law, robust=rb)
    assert all(r.damped for r in results)


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("name", ["paper", "panda", "kinova"])
def test_backends_agree_with_the_rank_guard_active(cases, name, law):
    sc = cases[name]
    guard = Robustness(damping_sigma=0.0, guard_sigma=3.0 * sigmas(sc, law, n=4).max())
    off = Robustness(damping_sigma=0.0, guard_sigma=0.0)
    guarded = run_pair(sc, law, n=4, robust=guard)
    free = run_pair(sc, law, n=4, robust=off)
    # the guard scales the kinematic rates wherever they would lower sigma_min
    acted = [not np.allclose(g.rates, f.rates, rtol=1e-9, atol=0.0) for g, f in zip(guarded, free, strict=True)]
    assert any(acted)


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("name", ["paper", "panda", "ur5-user-pi0"])
def test_backends_agree_with_the_switching_leakage_active(cases, name, law):
    sc = cases[name]
    c = sc.controller(law, backend="numpy")
    a0, m1 = c.initial_estimates[c.p:], c.m1
    r = 0.001 * np.abs(a0) + 1e-12  # a box far inside the states' 10 % offsets: the leak acts
    box = KinematicBox(a0[:m1] - r[:m1], a0[:m1] + r[:m1], a0[m1:] - r[m1:], a0[m1:] + r[m1:])
    rb = Robustness(damping_sigma=0.0, guard_sigma=0.0)
    leaky = run_pair(sc, law, robust=rb, parameter_set=box)
    plain = run_pair(sc, law, robust=rb, parameter_set=None)
    for a, b in zip(leaky, plain, strict=True):  # the estimates are off their start: it leaks
        assert not np.allclose(a.rates, b.rates, rtol=1e-9, atol=0.0)


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("name", ["paper", "panda", "kinova"])
def test_backends_agree_with_the_posture_option(cases, name, law):
    sc = cases[name]
    r = sc.robot
    q_rest = r.configuration(r.angles(sc.q0) + 0.3)
    held = run_pair(sc, law, robust=None, posture_gain=1.5, q_rest=q_rest)
    plain = run_pair(sc, law, robust=None)
    for a, b in zip(held, plain, strict=True):
        assert not np.allclose(a.dq_r, b.dq_r, rtol=1e-9, atol=0.0)


# -- the non-fused kinematics route -------------------------------------------------------------


@pytest.fixture(scope="module")
def tree():
    """The Panda with its fingers free (``lock=[]``): a prismatic joint off the end-effector
    chain (the second finger mimics the first and is locked by the URDF intake), so the
    compiled kinematics do not serve it (nv = 8, chain of 7)."""
    return arm_scenario(load_robot("panda", lock=[]))


@pytest.mark.parametrize("mode", ["paper", "robust"])
@pytest.mark.parametrize("law", LAWS)
def test_backends_agree_on_a_tree_robot(tree, law, mode):
    assert not tree.image.kin.fused_available()
    assert tree.robot.nv == 8
    results = run_pair(tree, law, robust=None if mode == "paper" else tree.robust)
    for r in results:  # the finger joints do not move the features
        assert np.abs(r.dq_r[7:]).max() < 1e-12 * max(1.0, np.abs(r.dq_r).max())


def non_fused(sc):
    """The scenario with a new image regressor whose kinematics refuse the fused route."""
    image = ImageRegressor(sc.robot, P.camera_generic(), P.kinematics_generic(sc.robot))
    assert (image.m1, image.m2) == (sc.image.m1, sc.image.m2)
    for a, b in zip(image.law_constants().args(), sc.image.law_constants().args(), strict=True):
        np.testing.assert_array_equal(a, b)
    image.kin.fused_available = lambda: False
    return sc.with_(image=image)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("name", ["panda-3pt", "kinova"])
def test_non_fused_route_equals_the_fused_route(cases, name, law, backend):
    sc = cases[name]
    slow = non_fused(sc)
    fast_ctrl = sc.controller(law, backend=backend, robust=None)
    slow_ctrl = slow.controller(law, backend=backend, robust=None)
    for t, inputs, est in states(sc, n=3, seed=4):
        for c in (fast_ctrl, slow_ctrl):
            c.set_estimates(_estimates_for(c, est))
        compare(slow_ctrl.step(t, **inputs), fast_ctrl.step(t, **inputs), tol=ROUTE_TOL)
        q = inputs["q"]
        for a, b in zip(slow_ctrl.features(q, inputs["dq"]), fast_ctrl.features(q, inputs["dq"]),
                        strict=True):
            assert a.shape == b.shape
            assert np.abs(a - b).max(initial=0.0) <= 1e-11 * max(1.0, np.abs(b).max(initial=0.0))


def test_a_closed_loop_is_the_same_run_on_both_backends(cases):
    """0.5 s of the paper case: numpy and numba controllers give the same trajectory."""
    from visadapt.sim import simulate

    sc = cases["paper"].with_(duration=0.5)
    runs = []
    for backend in BACKENDS:
        ctrl = sc.controller("inverse-jacobian", backend=backend)
        runs.append(simulate(sc.robot, sc.camera, ctrl, sc.trajectory, sc.q0, sc.dq0,
                             duration=0.5, torque_limits=False))
    a, b = runs
    assert a.status == b.status == "ok"
    np.testing.assert_allclose(a.q, b.q, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.estimates, b.estimates, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("law", LAWS)
def test_construction_assumes_nothing_about_the_neutral_configuration(tmp_path, law, backend):
    """A 12-DOF chain is singular at its neutral configuration (straight up): building a
    controller (which may warm its kernels up) must not fail there; stepping at q0 works."""
    from visadapt.experiments.bench.run import chain_urdf

    r = load_robot(chain_urdf(12, str(tmp_path)), ee_frame="tool", features=[[0.0, 0.0, 0.1]])
    sc = arm_scenario(r)
    for rb in (sc.robust, None):
        ctrl = sc.controller(law, backend=backend, robust=rb)
        t, inputs, est = next(states(sc, n=1))
        x0 = FeatureMeasurement(sc.robot, sc.camera)(sc.q0, np.zeros(r.nv))[0]
        ctrl.start(0.0, q=sc.q0, x=x0, x_d=sc.trajectory(0.0)[0])
        assert np.all(np.isfinite(ctrl.step(t, **inputs).command))


# -- the compiled-only sources (compiled_as) against their numpy definitions ------------------

def test_products_match_numpy():
    """mv / vm / mm / dot: the loop forms Numba runs give what ``@`` gives, on a row of a
    larger array and a transposed (non-contiguous) matrix too."""
    rng = np.random.default_rng(7)
    A, B, x, y = (rng.standard_normal((5, 4)), rng.standard_normal((4, 3)),
                  rng.standard_normal((2, 4)), rng.standard_normal(5))
    for name in BACKENDS:
        la = _jit.backend("visadapt._numerics.linalg", name)
        np.testing.assert_allclose(la.mv(A, x[1]), A @ x[1], rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(la.vm(y, A), y @ A, rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(la.mv(A.T, y), A.T @ y, rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(la.mm(A, B), A @ B, rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(la.dot(x[0], x[1]), x[0] @ x[1], rtol=1e-13, atol=1e-14)


def test_pack_round_trip_and_small_solve():
    rng = np.random.default_rng(3)
    parts = (rng.standard_normal((3, 4)), rng.standard_normal(5), np.zeros((0, 0)),
             rng.standard_normal((2, 3, 4)), np.zeros(0))
    for name in BACKENDS:
        la = _jit.backend("visadapt._numerics.linalg", name)
        buf, layout = la.pack(*parts)
        np.testing.assert_array_equal(la.unpack2(buf, layout, 0), parts[0])
        np.testing.assert_array_equal(la.unpack1(buf, layout, 1), parts[1])
        assert la.unpack2(buf, layout, 2).shape == (0, 0)
        np.testing.assert_array_equal(la.unpack3(buf, layout, 3), parts[3])
        assert la.unpack1(buf, layout, 4).shape == (0,)
        for r in (2, 3, 6):
            M = rng.standard_normal((r, r)) + r * np.eye(r)
            b = rng.standard_normal(r)
            np.testing.assert_allclose(la.solve_small(M, b), np.linalg.solve(M, b), rtol=1e-12)
    with pytest.raises(ValueError, match="1-3 dimensional"):
        _jit.backend("visadapt._numerics.linalg", "numpy").pack(np.zeros((1, 1, 1, 1)))


@pytest.mark.parametrize("robot", ["panda-3pt", "ur5-2pt"])
def test_compiled_feature_kinematics_match_the_reference(robot):
    """The loop form of feature_kinematics (Numba only) against KinematicRegressor.compute
    (the reference implementation) with the rate active, on seeded random states."""
    rob = (load_robot("panda", features=PANDA_3PT) if robot == "panda-3pt"
           else load_robot("ur5", features=[[0.0, 0.0, 0.1], [0.1, 0.05, 0.0]]))
    sc = arm_scenario(rob)
    kin = sc.image.kin
    assert kin.fused_available()
    fz = kin._fz
    compiled = _jit.backend("visadapt.regressors.kinematic", "numba").feature_kinematics
    rng = np.random.default_rng(11)
    for _ in range(5):
        q = rob.random_configuration(rng)
        dq = rng.standard_normal(rob.nv)
        A, JA, dJA = kin.compute(q, dq)
        Kr, R = kin.raw(q)
        A2, JA2, dJA2, dA2 = compiled(Kr, R, fz["BigT"], *fz["csr"], fz["n_points"], kin.n_chain,
                                      dq, True)
        scale = max(1.0, float(np.abs(dJA).max()))
        assert np.abs(A2 - kin.to_fused_layout(A)).max() < 1e-12
        assert np.abs(JA2 - kin.to_fused_layout(JA)).max() < 1e-12
        assert np.abs(dJA2 - kin.to_fused_layout(dJA)).max() < 1e-12 * scale
        dA_ref = np.einsum("kiam,i->kma", JA, dq).reshape(dA2.shape)
        assert np.abs(dA2 - dA_ref).max() < 1e-12 * scale
        A3, JA3, dJA3, dA3 = compiled(Kr, R, fz["BigT"], *fz["csr"], fz["n_points"], kin.n_chain,
                                      np.zeros(0), False)
        np.testing.assert_array_equal(A3, A2)
        np.testing.assert_array_equal(JA3, JA2)
        assert dJA3.shape[1] == 0 and dA3.shape[1] == 0


def test_stale_kernel_caches_are_pruned(tmp_path):
    """A kernel-source cache folder unused for STALE_CACHE_AGE goes; a recent one and the
    current one stay; other names are never touched."""
    import os
    import time

    current, old, recent, other = (tmp_path / n for n in ("numba-cur", "numba-old", "numba-new", "keep"))
    for d in (old, recent, other):
        d.mkdir()
        (d / "f.nbi").write_text("x")
    long_ago = time.time() - _jit.STALE_CACHE_AGE - 10
    os.utime(old, (long_ago, long_ago))
    os.utime(other, (long_ago, long_ago))
    _jit._prune_stale_caches(str(current))
    assert current.is_dir() and recent.is_dir() and other.is_dir()
    assert not old.exists()


@pytest.mark.parametrize("coordinates", ["full", "base"])
def test_compiled_regressor_products_match_assemble(coordinates):
    """The compiled regressor_products (columns of Y_d formed one at a time) against numpy's
    assemble-then-multiply, in full and base coordinates of the two-call form."""
    from visadapt.regressors import slotine_li as sl

    rng = np.random.default_rng(5)
    n, cols = 7, 70
    Y1, Y2 = rng.standard_normal((n, cols)), rng.standard_normal((n, cols))
    kept = np.sort(rng.choice(cols, 43, replace=False)).astype(np.int64)
    code = sl.FULL if coordinates == "full" else sl.BASE
    p = cols if coordinates == "full" else kept.size
    a, s = rng.standard_normal(p), rng.standard_normal(n)
    args = (Y1, Y2, Y2, False, code, kept, np.zeros((0, 0)), np.zeros(0), a, s)
    ref = _jit.backend("visadapt.regressors.slotine_li", "numpy").regressor_products(*args)
    got = _jit.backend("visadapt.regressors.slotine_li", "numba").regressor_products(*args)
    Y = 2.0 * Y1 - Y2 if coordinates == "full" else (2.0 * Y1 - Y2)[:, kept]
    for r, g, exact in zip(ref, got, (Y @ a, s @ Y), strict=True):
        np.testing.assert_allclose(r, exact, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(g, exact, rtol=1e-12, atol=1e-12)


PANDA_4PT = [[0.0, 0.0, 0.1], [0.15, 0.0, 0.05], [0.0, 0.15, 0.0], [-0.15, 0.0, 0.05]]


@pytest.fixture(scope="module")
def panda_4pt():
    """The 4-point Panda's scenario (its rigid-motion target takes a second to build), once."""
    return arm_scenario(load_robot("panda", features=PANDA_4PT))


@pytest.mark.parametrize("law", LAWS)
def test_backends_agree_with_the_least_squares_reference(panda_4pt, law):
    """Four points on the Panda (J*^ 8 x 7 of rank 6): robust mode's least-squares reference
    and its exact rate (eq. 23) are the same on both backends. The reference agrees to 1e-10;
    its rate carries the image residual outside the range of J*^ through G, whose condition
    number is up to 1 + damping_cond^2 = 901, so there rounding differences (fused multiply-adds,
    reassociated sums) grow to about 1e-8 of the largest entry, never more."""
    sc = panda_4pt
    assert sc.robust.least_squares
    results = run_pair(sc, law, tol=1e-7)
    for res in results:
        assert res.dq_r is not None and not res.damped
    assert all(np.all(np.isfinite(r.command)) for r in results)
