"""The lagging velocity servo's drive: its gains follow from T and the step, its response is the
first-order lag, and its integral action rejects what the arm's model lacks."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from visadapt.errors import InputError, InvalidTiming
from visadapt.sim.lagged_drive import LaggedDrive, drive_bandwidth


def test_gains_are_critically_damped_at_the_bandwidth_the_lag_and_the_step_give():
    assert drive_bandwidth(0.2, 0.001) == pytest.approx(50.0)  # 10 / T
    assert drive_bandwidth(0.005, 0.001) == pytest.approx(100.0)  # 0.1 / h binds
    d = LaggedDrive(3, 0.2, 0.001)
    assert (d.k_v, d.k_p) == pytest.approx((100.0, 2500.0))
    assert d.decay == pytest.approx(math.exp(-0.005))


def _double_integrator(drive, u, disturbance, steps):
    """Joints of unit inertia driven by the drive's acceleration held over each step, with a
    constant acceleration ``disturbance`` [rad/s^2] the drive does not know (exact per step)."""
    h, dq = drive.step, drive.v_ref.copy()
    drive.hold(u)
    for _ in range(steps):
        a = drive.acceleration(dq) + disturbance
        drive.advance(h * dq + 0.5 * h * h * a)
        dq = dq + h * a
    return dq


def test_the_sampled_loop_tracks_the_lag_and_rejects_a_constant_disturbance():
    u = np.array([0.5, -1.0])
    clean = LaggedDrive(2, 0.2, 0.001)
    for k in range(1, 4):  # without a disturbance: the lag, to the O(h^3) per step by which
        dq = _double_integrator(clean, u, 0.0, 100)  # a held acceleration's path is no exponential
        assert dq == pytest.approx(u * (1 - math.exp(-0.1 * k / 0.2)), rel=1e-5)
    rough = LaggedDrive(2, 0.2, 0.001)
    dist = np.array([-3.0, 2.0])  # e.g. dry friction over the joint's inertia
    dq = _double_integrator(rough, u, dist, 3000)  # 15 time constants
    assert dq == pytest.approx(u, rel=1e-5)  # no velocity error left: the integral action
    assert rough.position_error == pytest.approx(-dist / rough.k_p, rel=1e-4)
    rough.reset(np.array([0.1, 0.2]))
    assert np.array_equal(rough.v_ref, [0.1, 0.2]) and not rough.position_error.any()


@pytest.mark.parametrize("T, h, error", [(0.0, 0.001, InputError), (float("nan"), 0.001, InputError),
                                         (0.01, 0.02, InvalidTiming), (0.2, 0.0, InvalidTiming)])
def test_a_drive_refuses_a_lag_or_step_it_cannot_realise(T, h, error):
    with pytest.raises(error):
        LaggedDrive(2, T, h)


# --- the drive in the MuJoCo plant --------------------------------------------------------

Q0 = [0.0, -1.2, 1.6, -1.9, -1.57, 0.0]
U = np.array([0.1, -0.2, 0.15, 0.3, -0.25, 0.7])


@functools.cache
def _ur5():
    pytest.importorskip("mujoco")
    from visadapt import load_robot

    return load_robot("ur5", features=[[0.0, 0.0, 0.1]])


def _twin(**imperfections):
    from visadapt.sim.imperfections import PlantImperfections
    from visadapt.sim.mujoco_plant import MujocoPlant

    robot = _ur5()
    plant = MujocoPlant(robot, "velocity", servo_time_constant=0.2,
                        imperfections=PlantImperfections(**imperfections))
    plant.reset(robot.configuration(Q0), np.zeros(robot.nv))
    plant.hold(U)
    return plant


def test_the_twins_lagging_servo_is_the_first_order_lag_under_gravity():
    plant = _twin()
    for k in range(1, 9):  # 0.8 s in 0.1 s: within 2e-5 of the largest command
        plant.advance(0.1)
        assert np.abs(plant.dq - U * (1 - math.exp(-0.1 * k / 0.2))).max() < 2e-5 * np.abs(U).max()


def test_the_twins_servo_overcomes_dry_friction_its_proportional_loop_would_stick_on():
    """Friction 1.4 N m on the UR5's last joint: a proportional loop M (u - dq) / T would hold
    it for |u| < T f / M_66 = 1.5 rad/s; the drive moves it at the command, its position
    error holding the friction, ``(K_p M)^-1 f sign(u)``."""
    plant = _twin(friction=1.4, armature=0.17)
    M, _ = plant.dynamics(plant.q, np.zeros(6))
    assert 0.2 * 1.4 / M[5, 5] > 2.0 * U[5]  # the command is inside the proportional loop's band
    plant.advance(3.0)
    assert plant.dq == pytest.approx(U, rel=2e-3, abs=1e-4)
    M, _ = plant.dynamics(plant.q, plant.dq)
    v_ref, error = plant.servo_state()
    assert v_ref == pytest.approx(U, rel=1e-6)
    held = np.linalg.solve(M, 1.4 * np.sign(U)) / plant.drive.k_p
    assert error == pytest.approx(held, rel=0.05, abs=1e-5)


def test_a_reset_twin_holds_its_velocity_and_only_lagging_servos_have_a_drive_state():
    from visadapt.sim.mujoco_plant import MujocoPlant

    plant = _twin(damping=2.8, armature=0.17)
    dq0 = U[::-1].copy()
    plant.reset(plant.q, dq0)
    assert np.array_equal(plant.servo_state()[0], dq0) and not plant.servo_state()[1].any()
    plant.hold(dq0)
    plant.advance(0.5)  # in steady state from the start: the damping rejected
    assert np.abs(plant.dq - dq0).max() < 2e-3 * np.abs(dq0).max()
    assert plant.describe()["servo_bandwidth_per_s"] == pytest.approx(50.0)
    with pytest.raises(InputError, match="servo time constant"):
        MujocoPlant(_ur5(), "velocity").servo_state()
