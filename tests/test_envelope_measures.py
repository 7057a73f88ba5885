"""Issue 12's robust measures for real cameras and drives: each one active where it should
be, converging with it, and absent from paper mode."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from visadapt.envelope import Cell, build
from visadapt.robot import load_robot
from visadapt.scenarios.base import run
from visadapt.scenarios.generic import arm_scenario, dynamic_adaptation_gain


def test_dynamic_gain_is_bounded_at_one_moving_state_per_joint():
    """Every parameter's Gamma_d keeps Y Gamma_d Y^T <= kappa_d omega_k^2 M on the diagonal
    also when a single joint moves (UR5: the typical state alone gave 1.7e7 on a wrist
    inertia, whose estimate noise then drove to 3400 kg m^2)."""
    sc = arm_scenario(load_robot("ur5", features=[[0.0, 0.0, 0.1]]), duration=1.0)
    G = np.diag(sc.gains.Gamma_d)
    assert G.max() < 1e4 and G.min() > 0
    M = pin.crba(sc.robot.model, sc.robot.model.createData(), sc.q0)
    rate2 = 0.3 * 100.0**2
    for j in range(sc.robot.nv):
        e = np.zeros(sc.robot.nv)
        e[j] = 0.1
        Y = sc.dynamics(sc.q0, e, e, 10.0 * e)
        S = np.einsum("ji,i,ji->j", Y, G, Y)
        assert np.all(S <= rate2 * np.diag(M) * (1 + 1e-9))
    # an explicit joint speed only adds states: never a larger gain
    Gs = dynamic_adaptation_gain(sc.dynamics, sc.q0, M, np.zeros(sc.robot.nv), 10.0, rate2,
                                 joint_speed=0.5)
    assert np.diag(Gs).max() < 1e4


def test_noisy_camera_no_longer_trips_the_ur5_wrist_torque():
    """UR5, inverse-Jacobian, 30 Hz, 2 frames, 1 px noise: the torque stop ended this cell at
    4.1 s (wrist joint 4 commanded > 10 x its 28 N m); with the bounded Gamma_d it runs
    within the effort limits."""
    sc, sensors = build(Cell(robot="ur5", controller="inverse-jacobian", mode="robust",
                             camera_hz=30.0, latency_frames=2, noise_px=1.0, duration=8.0))
    res = run(sc, "inverse-jacobian", sensors=sensors)
    s = res.summary()
    assert res.status == "ok", res.status
    assert s["peak_command_over_limit"] < 1.0
    assert s["rms_error_last_5s_px"] < 3.0
