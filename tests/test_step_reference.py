"""The controller step gives exactly the saved numbers (``tests/data/step_reference.npz``,
written by ``python scripts/step_reference.py``): every law, paper and robust mode, the
paper's arm and the Panda with 1 and 3 points, both backends, on seeded random states; the
checked, unchecked and keyword forms of the step alike. Bit for bit: a change that makes
the step cheaper must not change a number it returns."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("step_reference", ROOT / "scripts" / "step_reference.py")
ref = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ref)
SCENARIOS = ref.scenarios()


@pytest.fixture(scope="module")
def saved():
    with np.load(ref.DEFAULT) as data:
        return dict(data)


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_step_gives_the_saved_numbers(saved, name):
    sc = SCENARIOS[name]()
    checked = 0
    for law in ref.LAWS:
        start = None
        for backend in ("numpy", "numba"):
            ctrl = sc.controller(law, backend=backend)
            start = start or ref.started(sc, ctrl)
            for i, (state, m, r) in enumerate(ref.cases(sc, start, ref._seed(name, law))):
                forms = (ctrl.step(state, m, r), ctrl.step_unchecked(state, m, r))
                for res in forms:
                    for f in ref.FIELDS:
                        key, value = f"{name}/{law}/{backend}/{i}/{f}", getattr(res, f)
                        assert (value is None) == (key not in saved), key
                        if value is not None:
                            np.testing.assert_array_equal(np.asarray(value), saved[key], err_msg=key)
                            checked += 1
    assert checked == 2 * sum(k.startswith(name + "/") for k in saved)


def test_keyword_step_gives_the_saved_numbers(saved):
    name, law = "panda1-robust", "inverse-jacobian"
    sc = SCENARIOS[name]()
    ctrl = sc.controller(law, backend="numba")
    state, m, r = next(iter(ref.cases(sc, ref.started(sc, ctrl), ref._seed(name, law))))
    ctrl._state = state  # the keyword form steps on the object's own state
    res = ctrl.step(m.t, q=m.q, dq=m.dq, x=m.x, dx=m.dx, x_d=r.x_d, dx_d=r.dx_d, ddx_d=r.ddx_d)
    np.testing.assert_array_equal(res.command, saved[f"{name}/{law}/numba/0/command"])


def test_a_changed_number_is_seen(saved):
    """The comparison can fail: a state one ulp off gives other numbers."""
    name, law = "panda1-robust", "transpose-jacobian"
    sc = SCENARIOS[name]()
    ctrl = sc.controller(law, backend="numba")
    state, m, r = next(iter(ref.cases(sc, ref.started(sc, ctrl), ref._seed(name, law))))
    res = ctrl.step(state, m._replace(dq=np.nextafter(m.dq, np.inf)), r)
    assert not np.array_equal(res.command, saved[f"{name}/{law}/numba/0/command"])
