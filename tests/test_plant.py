"""Identifying a velocity servo's lag from a log of commands and measured velocities."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import robot

from visadapt.errors import InputError, InvalidTiming, ShapeError
from visadapt.sim.plant import VelocityPlant, identify_servo_lag


def _step_log(T, period=0.005, steps=100):
    """Commands and measured velocities of a lagged VelocityPlant under a two-level step."""
    r = robot("panda")
    plant = VelocityPlant(r, time_constant=T, integrator_step=0.001)
    plant.reset(r.configuration(np.zeros(r.nv)), np.zeros(r.nv))
    u = np.outer(np.where(np.arange(steps) < steps // 2, 1.0, -0.5), 0.1 + 0.05 * np.arange(r.nv))
    v = [plant.dq.copy()]
    for k in range(steps):
        plant.hold(u[k])
        plant.advance(period)
        v.append(plant.dq.copy())
    return u, np.array(v)


def test_a_step_response_gives_the_time_constant():
    """Exact on the simulated lag (the RK4 of a linear lag at 1 ms is exact to ~1e-9 at 0.2 s);
    within 3 % with measurement noise a tenth of the step's smallest velocity change."""
    u, v = _step_log(0.2)
    assert identify_servo_lag(u, v, 0.005) == pytest.approx(0.2, rel=1e-6)
    noisy = v + 0.005 * np.random.default_rng(0).standard_normal(v.shape)
    assert identify_servo_lag(u, noisy, 0.005) == pytest.approx(0.2, rel=0.03)
    assert identify_servo_lag(*_step_log(0.05), 0.005) == pytest.approx(0.05, rel=1e-6)


def test_logs_that_identify_nothing_are_one_line_errors():
    u, v = _step_log(0.2, steps=10)
    with pytest.raises(ShapeError):
        identify_servo_lag(u, v[:-1], 0.005)
    with pytest.raises(InvalidTiming):
        identify_servo_lag(u, v, 0.0)
    with pytest.raises(InputError, match="no excitation"):
        identify_servo_lag(np.zeros((5, 2)), np.zeros((6, 2)), 0.005)
    with pytest.raises(InputError, match="no first-order lag"):
        identify_servo_lag(np.zeros((5, 1)), np.arange(1.0, 7.0)[:, None], 0.005)  # growing
    bad = v.copy()
    bad[3, 0] = np.nan
    with pytest.raises(InputError, match="finite"):
        identify_servo_lag(u, bad, 0.005)
