"""The controller step gives exactly the saved numbers (``tests/data/step_reference.npz``,
written by ``python scripts/step_reference.py``): every law, paper and robust mode, the
paper's arm and the Panda with 1 and 3 points, both backends, on seeded random states; the
checked, unchecked and keyword forms of the step alike. Bit for bit: a change that makes
the step cheaper must not change a number it returns."""

from __future__ import annotations

import importlib.util
from functools import cache
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("step_reference", ROOT / "scripts" / "step_reference.py")
ref = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ref)
SCENARIOS = ref.scenarios()


@cache
def scenario(name: str):
    """The scenario ``name``, built once per session."""
    return SCENARIOS[name]()


@pytest.fixture(scope="module")
def saved():
    with np.load(ref.DEFAULT) as data:
        return dict(data)


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_step_gives_the_saved_numbers(saved, name):
    sc = scenario(name)
    keys = set()
    for law in ref.LAWS:
        start = None
        for backend in ("numpy", "numba"):
            ctrl = sc.controller(law, backend=backend)
            start = start or ref.started(sc, ctrl)
            for i, (state, m, r) in enumerate(ref.cases(sc, start, ref._seed(name, law))):
                key = f"{name}/{law}/{backend}/{i}"
                keys.add(key)
                for form, res in (("step", ctrl.step(state, m, r)), ("step_unchecked", ctrl.step_unchecked(state, m, r))):
                    assert not ref.differing(ref.record(res), saved[key]), (key, form, ref.differing(
                        ref.record(res), saved[key]))
    assert keys == {k for k in saved if k.startswith(name + "/")}


def test_keyword_step_gives_the_saved_numbers(saved):
    name, law = "panda1-robust", "inverse-jacobian"
    sc = scenario(name)
    ctrl = sc.controller(law, backend="numba")
    state, m, r = next(iter(ref.cases(sc, ref.started(sc, ctrl), ref._seed(name, law))))
    ctrl._state = state  # the keyword form steps on the object's own state
    res = ctrl.step(m.t, q=m.q, dq=m.dq, x=m.x, dx=m.dx, x_d=r.x_d, dx_d=r.dx_d, ddx_d=r.ddx_d)
    assert not ref.differing(ref.record(res), saved[f"{name}/{law}/numba/0"])


def test_a_changed_number_is_seen(saved):
    """The comparison can fail: a state one ulp off gives other numbers."""
    name, law = "panda1-robust", "transpose-jacobian"
    sc = scenario(name)
    ctrl = sc.controller(law, backend="numba")
    state, m, r = next(iter(ref.cases(sc, ref.started(sc, ctrl), ref._seed(name, law))))
    res = ctrl.step(state, m._replace(dq=np.nextafter(m.dq, np.inf)), r)
    assert "command" in ref.differing(ref.record(res), saved[f"{name}/{law}/numba/0"])
