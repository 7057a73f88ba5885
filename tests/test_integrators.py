"""The held-torque RK4 set up once (visadapt.sim.integrators.HeldTorqueRK4): the numbers of a
fresh one at every call, of the plain loop to rounding, its inputs untouched, new outputs."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from visadapt._numerics.jit import numba_available
from visadapt.sim.integrators import HeldTorqueRK4, _rk4_held_torque_plain, is_vector_space


@pytest.fixture(scope="module")
def arm():
    """A 3-joint revolute chain (a vector-space configuration) with its inputs."""
    m = pin.Model()
    parent = 0
    for i in range(3):
        parent = m.addJoint(parent, pin.JointModelRZ() if i != 1 else pin.JointModelRY(),
                            pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.3 * (i > 0)])), f"j{i}")
        m.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
    rng = np.random.default_rng(1)
    return m, rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3), rng.uniform(-2, 2, 3)


def test_one_set_up_stepper_repeats_a_fresh_ones_bits_and_the_plain_loop(arm):
    m, q0, v0, tau = arm
    assert is_vector_space(m)
    rk4 = HeldTorqueRK4(m, m.createData())
    assert rk4.compiled == numba_available()  # the compiled stages where Numba is
    inputs = (q0.copy(), v0.copy(), tau.copy())
    q1, v1 = rk4(q0, v0, tau, 0.001, 5)
    q2, v2 = rk4(q1, v1, tau, 0.001, 5)  # the buffers reused
    fq2, fv2 = HeldTorqueRK4(m, m.createData())(q1, v1, tau, 0.001, 5)
    assert np.array_equal(q2, fq2) and np.array_equal(v2, fv2)  # bit for bit
    for a, b in zip((q0, v0, tau), inputs, strict=True):
        assert np.array_equal(a, b)  # inputs untouched
    assert not np.shares_memory(q1, q2) and not np.shares_memory(v1, v2)  # new arrays
    pq, pv = _rk4_held_torque_plain(m, m.createData(), q0, v0, tau, 0.001, 10)
    np.testing.assert_allclose(np.r_[q2, v2], np.r_[pq, pv], rtol=0, atol=1e-12)
    assert np.abs(q2 - q0).max() > 1e-4  # it moved


def test_without_numba_it_is_the_plain_loop(arm, monkeypatch):
    m, q0, v0, tau = arm
    monkeypatch.setenv("VISADAPT_NUMBA", "0")
    rk4 = HeldTorqueRK4(m, m.createData())
    assert not rk4.compiled
    q, v = rk4(q0, v0, tau, 0.002, 3)
    pq, pv = _rk4_held_torque_plain(m, m.createData(), q0, v0, tau, 0.002, 3)
    assert np.array_equal(q, pq) and np.array_equal(v, pv)
