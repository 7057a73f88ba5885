"""The controllers' hot paths agree with the reference (generic) path.

``Controller.step`` runs the fused path (coefficients contracted with the estimates first,
the inverse from the Gram matrix) and, when Numba is installed, its compiled kernels. Both
must give the generic path's command, rates and diagnostics to rounding, in paper and robust
mode, for every law, and fall back to the numpy path in the regimes the kernels leave to it.
"""

from __future__ import annotations

import numpy as np
import pytest

from visadapt.controllers import Robustness
from visadapt.robot import load_robot
from visadapt.scenarios.generic import arm_scenario
from visadapt.scenarios.paper import paper_scenario
from visadapt.simulation import FeatureMeasurement

LAWS = ("inverse-jacobian", "transpose-jacobian", "kinematic")
FIELDS = ("command", "rates", "error", "z_hat", "sigma_min", "s", "dq_r", "ddq_r", "damped")


@pytest.fixture(scope="module")
def cases():
    panda = load_robot("panda", features=[[0.0, 0.0, 0.1]])
    return {
        "paper": paper_scenario(),
        "paper-robust": paper_scenario(mode="robust"),
        "panda": arm_scenario(panda),
        "panda-3pt": arm_scenario(panda.with_features([[0.0, 0.0, 0.1], [0.15, 0.0, 0.05],
                                                        [0.0, 0.15, 0.0]])),
    }


def _states(sc, n=4, seed=0):
    rng = np.random.default_rng(seed)
    meas = FeatureMeasurement(sc.robot, sc.camera)
    for _ in range(n):
        t = float(rng.uniform(0.0, 5.0))
        q = sc.robot.configuration(sc.robot.angles(sc.q0) + 0.05 * rng.standard_normal(sc.robot.nv))
        dq = 0.3 * rng.standard_normal(sc.robot.nv)
        x, dx, _ = meas(q, dq)
        x = x + rng.standard_normal(x.size)
        yield rng, (t, q, dq, x, dx, *sc.trajectory(t))


def _compare(r1, r2, tol):
    for f in FIELDS:
        a, b = getattr(r1, f), getattr(r2, f)
        if a is None or isinstance(a, bool | np.bool_):
            assert a == b, f
            continue
        a, b = np.asarray(a, float), np.asarray(b, float)
        assert a.shape == b.shape, f
        err = np.abs(a - b).max() / max(1.0, np.abs(b).max())
        assert err < tol, (f, err)


def _paths(ctrl):
    paths = [ctrl._step_fused]
    if ctrl._fz is not None and ctrl._fz.nb is not None:
        paths.append(ctrl._step_compiled)
    return paths


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("name", ["paper", "paper-robust", "panda", "panda-3pt"])
def test_fast_paths_match_the_generic_path(cases, name, law):
    sc = cases[name]
    for robust in ("scenario", "paper"):
        ctrl = sc.controller(law, **({"robust": None} if robust == "paper" else {}))
        assert ctrl._fz is not None
        for rng, args in _states(sc):
            est0 = ctrl.initial_estimates
            est = est0 * (1 + 0.1 * rng.standard_normal(est0.size))
            for path in _paths(ctrl):
                ctrl.set_estimates(est)
                ctrl._thresholds = None
                ref = ctrl._step_generic(*args)
                ctrl._thresholds = None
                # multi-point J*^ is less well conditioned: the Gram route loses a few digits
                _compare(path(*args), ref, 1e-8 if sc.robot.n_features > 1 else 1e-11)


@pytest.mark.parametrize("law", LAWS)
def test_damped_and_guarded_regimes_match(cases, law):
    """Damping and the rank guard (forced on): the compiled path hands over to numpy."""
    sc = cases["panda"]
    rb = Robustness(damping_sigma=1e9, damping_max=0.3, guard_sigma=1e9)
    ctrl = sc.controller(law, robust=rb)
    for _, args in _states(sc, n=2, seed=3):
        ctrl._thresholds = None
        ref = ctrl._step_generic(*args)
        ctrl._thresholds = None
        res = ctrl.step(*args)
        assert res.damped and ref.damped
        _compare(res, ref, 1e-10)


def test_public_step_is_the_fast_path_and_still_validates(cases):
    from visadapt.errors import NonFiniteInput, ShapeError

    sc = cases["panda"]
    ctrl = sc.controller("inverse-jacobian")
    _, args = next(_states(sc, n=1))
    _compare(ctrl.step(*args), ctrl._step_generic(*args), 1e-11)
    _compare(ctrl._step_trusted(*args), ctrl._step_generic(*args), 1e-11)
    bad = list(args)
    bad[2] = np.full(sc.robot.nv, np.nan)
    with pytest.raises(NonFiniteInput):
        ctrl.step(*bad)
    bad = list(args)
    bad[1] = np.zeros(3)
    with pytest.raises(ShapeError, match="'q'"):
        ctrl.step(*bad)


def test_numpy_fused_kinematics_match_the_reference_regressor(cases):
    sc = cases["panda-3pt"]
    kin = sc.image.kin
    assert kin.fused_available()
    rng = np.random.default_rng(5)
    N, M, n = kin.n_features, kin.M, kin.nv
    for _ in range(3):
        q = sc.robot.random_configuration(rng)
        dq = rng.standard_normal(n)
        A, JA, dJA = kin.compute(q, dq)
        A2, JJ, dA = kin.fused(q, dq)
        np.testing.assert_allclose(A2.reshape(N, M, 3).transpose(0, 2, 1), A, atol=1e-12)
        np.testing.assert_allclose(
            JJ[:, :, :3 * M].reshape(N, n, M, 3).transpose(0, 1, 3, 2), JA, atol=1e-12)
        np.testing.assert_allclose(
            JJ[:, :, 3 * M:].reshape(N, n, M, 3).transpose(0, 1, 3, 2), dJA, atol=1e-11)


def test_policies_of_subclasses_are_called_not_copied(cases):
    """A Robustness whose normalisation differs, or a law whose feedback differs, is called
    from Python by the compiled path (its self-checks notice)."""
    from visadapt.controllers import InverseJacobianController

    class Halved(Robustness):
        def normalisation(self, Y_star, Y_perp):
            fz, fp = super().normalisation(Y_star, Y_perp)
            return 0.5 * fz, 0.5 * fp

    class Extra(InverseJacobianController):
        def _feedback(self, s, ref):
            return super()._feedback(s, ref) - 0.1 * (ref.J_hat.T @ (ref.J_hat @ s))

    sc = cases["panda"]
    rb = sc.robust
    halved = Halved(**{f: getattr(rb, f) for f in rb.__dataclass_fields__})
    ctrl = sc.controller("inverse-jacobian", robust=halved)
    assert ctrl._fz.nb.norm == 2
    extra = Extra(sc.image, sc.dynamics, sc.gains, a_z_hat=sc.a_z_hat0,
                  a_zperp_hat=sc.a_zperp_hat0, a_d_hat=sc.a_d_hat0, robust=rb)
    assert extra._fz.nb.fb_caller
    for c in (ctrl, extra):
        for _, args in _states(sc, n=2, seed=9):
            c._thresholds = None
            ref = c._step_generic(*args)
            c._thresholds = None
            _compare(c._step_compiled(*args), ref, 1e-11)


def test_simulation_uses_the_fast_path_and_records_the_same_run(cases):
    """A short closed loop: fused numpy path vs compiled path, same trajectory to rounding."""
    sc = cases["paper"].with_(duration=0.5)
    from visadapt.simulation import simulate

    runs = []
    for compiled in (False, True):
        ctrl = sc.controller("inverse-jacobian")
        if not compiled:
            ctrl._fz.nb = None
        else:
            assert ctrl._fz.nb is not None, "the fast extra (numba) is part of the test install"
        runs.append(simulate(sc.robot, sc.camera, ctrl, sc.trajectory, sc.q0, sc.dq0,
                             duration=0.5, torque_limits=False))
    a, b = runs
    assert a.status == b.status == "ok"
    np.testing.assert_allclose(a.q, b.q, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.estimates, b.estimates, rtol=1e-9, atol=1e-12)
