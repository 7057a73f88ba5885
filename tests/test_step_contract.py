"""The contract of ``Controller.step`` / ``start`` / ``reset`` (controllers/controller.py).

* step is pure: the same inputs give the same result, twice, whatever was stepped in
  between; it changes neither the estimates nor what start fixed.
* start fixes t0 (robust mode's gain ramp runs on t - t0) and robust mode's start-relative
  thresholds; in robust mode with relative thresholds step before start raises NotStarted;
  reset returns to the initial estimates, not started.
* every input is checked: NaN/inf raises NonFiniteInput naming exactly that argument, a
  wrong shape ShapeError naming it; the inputs are keyword-only.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import robot, step_inputs

from visadapt.camera.features import FeatureMeasurement
from visadapt.errors import NonFiniteInput, NotStarted, ShapeError
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.experiments.scenarios.paper import paper_scenario
from visadapt.laws import CONTROLLERS, Robustness
from visadapt.regressors import image as im

LAWS = tuple(CONTROLLERS)
BACKENDS = ("numpy", "numba")
INPUTS = ("q", "dq", "x", "dx", "x_d", "dx_d", "ddx_d")
FIELDS = ("command", "rates", "error", "z_hat", "sigma_min", "s", "dq_r", "ddq_r", "damped")


@pytest.fixture(scope="module")
def scenarios():
    return {"paper": paper_scenario(mode="robust"), "kinova": arm_scenario(robot("kinova"))}


def inputs_at(sc, t=0.8, seed=0, spread=0.05):
    rng = np.random.default_rng(seed)
    r = sc.robot
    q = r.configuration(r.angles(sc.q0) + spread * rng.standard_normal(r.nv))
    dq = 0.3 * rng.standard_normal(r.nv)
    x, dx, _ = FeatureMeasurement(r, sc.camera)(q, dq)
    return step_inputs(q, dq, x + rng.standard_normal(x.size), dx, sc.trajectory(t))


def started(sc, law, backend="numpy", t0=0.0, **kw):
    ctrl = sc.controller(law, backend=backend, **kw)
    x0 = FeatureMeasurement(sc.robot, sc.camera)(sc.q0, np.zeros(sc.robot.nv))[0]
    ctrl.start(t0, q=sc.q0, x=x0, x_d=sc.trajectory(t0)[0])
    return ctrl


def same(a, b):
    for f in FIELDS:
        u, v = getattr(a, f), getattr(b, f)
        if u is None or isinstance(u, bool | np.bool_):
            assert u == v, f
        else:
            np.testing.assert_array_equal(u, v, err_msg=f)


def state(ctrl):
    return (ctrl.estimates.copy(), ctrl.started, ctrl.start_time, ctrl.thresholds)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("name", ["paper", "kinova"])
def test_step_is_pure(scenarios, name, law, backend):
    sc = scenarios[name]
    ctrl = started(sc, law, backend)
    ctrl.set_estimates(ctrl.estimates * 1.05)
    before = state(ctrl)
    inputs = inputs_at(sc)
    first = ctrl.step(0.8, **inputs)
    keep = {k: v.copy() for k, v in inputs.items()}
    second = ctrl.step(0.8, **inputs)
    same(first, second)
    # a step elsewhere in between (another time, state and estimates' use) changes nothing
    other = ctrl.step(2.5, **inputs_at(sc, t=2.5, seed=9, spread=0.2))
    assert not np.array_equal(other.command, first.command)
    same(ctrl.step(0.8, **inputs), first)
    after = state(ctrl)
    np.testing.assert_array_equal(after[0], before[0])
    assert after[1:] == before[1:]
    for k, v in inputs.items():  # the inputs are not written to
        np.testing.assert_array_equal(v, keep[k], err_msg=k)
    # the result does not alias anything a later step writes into
    saved = {f: np.copy(getattr(first, f)) for f in FIELDS if getattr(first, f) is not None}
    ctrl.step(1.7, **inputs_at(sc, t=1.7, seed=3, spread=0.2))
    for f, v in saved.items():
        np.testing.assert_array_equal(getattr(first, f), v, err_msg=f)


@pytest.mark.parametrize("law", LAWS)
def test_start_reset_and_not_started(scenarios, law):
    sc = scenarios["paper"]
    rb = sc.robust
    assert rb.needs_start  # relative thresholds
    ctrl = sc.controller(law, backend="numpy")
    assert not ctrl.started and ctrl.thresholds is None
    inputs = inputs_at(sc)
    with pytest.raises(NotStarted):
        ctrl.step(0.8, **inputs)
    # start fixes the thresholds from sigma_min(J*^) at the start (reference image model)
    x0 = FeatureMeasurement(sc.robot, sc.camera)(sc.q0, np.zeros(3))[0]
    x_d0 = sc.trajectory(0.0)[0]
    ctrl.start(0.0, q=sc.q0, x=x0, x_d=x_d0)
    _, a_z, a_p = ctrl.split_estimates()
    J = im.J_star(sc.image.evaluate(sc.q0), x0, x_d0, a_z, a_p)
    sigma0 = np.linalg.svd(J, compute_uv=False)[-1]
    np.testing.assert_allclose(ctrl.thresholds, (rb.damping_rel * sigma0, rb.guard_rel * sigma0),
                               rtol=1e-10)
    assert ctrl.started and ctrl.start_time == 0.0
    ref = ctrl.step(0.8, **inputs)
    # the gain ramp runs on t - t0: started at t0 = 2, stepped at 2.8 == started at 0, at 0.8
    late = sc.controller(law, backend="numpy")
    late.start(2.0, q=sc.q0, x=x0, x_d=x_d0)
    assert late.start_time == 2.0 and late.thresholds == ctrl.thresholds
    same(late.step(2.8, **inputs), ref)
    assert not np.allclose(late.step(0.8, **inputs).rates, ref.rates, rtol=1e-6, atol=0.0)
    # reset: initial estimates, not started; a second start refixes from the estimates now
    ctrl.set_estimates(ctrl.estimates * 1.2)
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.estimates, ctrl.initial_estimates)
    assert not ctrl.started
    with pytest.raises(NotStarted):
        ctrl.step(0.8, **inputs)
    ctrl.start(0.0, q=sc.q0, x=x0, x_d=x_d0)
    same(ctrl.step(0.8, **inputs), ref)
    ctrl.set_estimates(ctrl.estimates * 1.2)
    thresholds = ctrl.thresholds
    ctrl.start(0.0, q=sc.q0, x=x0, x_d=x_d0)
    assert ctrl.thresholds != thresholds


def test_paper_mode_and_absolute_thresholds_need_no_start(scenarios):
    sc = scenarios["paper"]
    inputs = inputs_at(sc)
    paper = sc.controller("inverse-jacobian", backend="numpy", robust=None)
    assert paper.started
    res = paper.step(0.8, **inputs)
    paper.start(5.0, q=inputs["q"], x=inputs["x"], x_d=inputs["x_d"])  # no ramp: same law
    same(paper.step(0.8, **inputs), res)
    absolute = sc.controller("kinematic", backend="numpy",
                             robust=Robustness(damping_sigma=10.0, guard_sigma=20.0))
    assert absolute.started and absolute.thresholds == (10.0, 20.0)
    absolute.step(0.8, **inputs)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("name", ["paper", "kinova"])
def test_non_finite_inputs_are_named(scenarios, name, law, backend):
    sc = scenarios[name]
    ctrl = started(sc, law, backend)
    inputs = inputs_at(sc)
    for key in INPUTS:
        for bad in (np.nan, np.inf, -np.inf):
            for i in (0, inputs[key].size - 1):
                v = inputs[key].copy()
                v[i] = bad
                with pytest.raises(NonFiniteInput) as info:
                    ctrl.step(0.8, **{**inputs, key: v})
                assert info.value.name == key
    # several bad inputs: the first in the documented order is named
    with pytest.raises(NonFiniteInput) as info:
        ctrl.step(0.8, **{**inputs, "ddx_d": inputs["ddx_d"] * np.nan, "dx": inputs["dx"] * np.nan})
    assert info.value.name == "dx"
    for t in (np.nan, np.inf):
        with pytest.raises(NonFiniteInput) as info:
            ctrl.step(t, **inputs)
        assert info.value.name == "t"
    for key in ("q", "x", "x_d"):
        args = {"q": inputs["q"], "x": inputs["x"], "x_d": inputs["x_d"]}
        args[key] = args[key] * np.nan
        with pytest.raises(NonFiniteInput) as info:
            ctrl.start(0.0, **args)
        assert info.value.name == key
    with pytest.raises(NonFiniteInput) as info:
        ctrl.start(np.nan, q=inputs["q"], x=inputs["x"], x_d=inputs["x_d"])
    assert info.value.name == "t"


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("name", ["paper", "kinova"])
def test_wrong_shapes_are_named(scenarios, name, law):
    sc = scenarios[name]
    ctrl = started(sc, law)
    inputs = inputs_at(sc)
    r = sc.robot
    expected = {"q": r.model.nq, "dq": r.nv}
    for key in INPUTS:
        size = expected.get(key, 2 * r.n_features)
        for bad in (np.zeros(size + 1), np.zeros(size - 1), np.zeros((1, size)), np.float64(0.0)):
            with pytest.raises(ShapeError) as info:
                ctrl.step(0.8, **{**inputs, key: bad})
            assert info.value.name == key
            assert info.value.expected == (size,)
    if r.model.nq != r.nv:  # a velocity-sized q (the Kinova's continuous joints) is refused
        with pytest.raises(ShapeError) as info:
            ctrl.step(0.8, **{**inputs, "q": r.angles(inputs["q"])})
        assert info.value.name == "q" and info.value.expected == (r.model.nq,)
    for key in ("q", "x", "x_d"):
        args = {"q": inputs["q"], "x": inputs["x"], "x_d": inputs["x_d"]}
        args[key] = np.zeros(args[key].size + 1)
        with pytest.raises(ShapeError) as info:
            ctrl.start(0.0, **args)
        assert info.value.name == key


def test_inputs_are_keyword_only(scenarios):
    sc = scenarios["paper"]
    ctrl = started(sc, "inverse-jacobian")
    inputs = inputs_at(sc)
    positional = [inputs[k] for k in INPUTS]
    with pytest.raises(TypeError):
        ctrl.step(0.8, *positional)
    with pytest.raises(TypeError):
        ctrl.step(0.8, inputs["q"], **{k: v for k, v in inputs.items() if k != "q"})
    with pytest.raises(TypeError):  # a missing input is an error, not a default
        ctrl.step(0.8, **{k: v for k, v in inputs.items() if k != "ddx_d"})
    with pytest.raises(TypeError):
        ctrl.start(0.0, inputs["q"], inputs["x"], inputs["x_d"])
    same(ctrl.step(t=0.8, **inputs), ctrl.step(0.8, **inputs))


@pytest.mark.parametrize("field, value", [("ramp_eps", 0.0), ("ramp_eps", 1.5), ("ramp_tau", -1.0),
                                          ("leakage", 1), ("dead_zone", "abc"),
                                          ("y_ref_z", 0.0), ("damping_sigma", -2.0),
                                          ("null_space_damping", 1)])
def test_robustness_options_are_validated_naming_the_field(field, value):
    from visadapt.errors import InvalidGain
    from visadapt.laws import Robustness

    with pytest.raises(InvalidGain, match=field):
        Robustness(**{field: value})


@pytest.mark.parametrize("cond", [0.0, 1.0, 0.5])
def test_the_least_squares_reference_needs_a_condition_bound_above_one(cond):
    """Its damping is sigma_1 / damping_cond: off (0) or >= sigma_1 (<= 1) is refused, naming
    the field; the wide-J case keeps 0 as "off"."""
    from visadapt.errors import InvalidGain
    from visadapt.laws import Robustness

    with pytest.raises(InvalidGain, match="damping_cond"):
        Robustness(least_squares=True, damping_cond=cond)
    assert Robustness(damping_cond=cond).ls_damping == (0.0 if cond == 0 else 1.0 / cond)
    assert Robustness(least_squares=True, damping_cond=40.0).ls_damping == 1.0 / 40.0
