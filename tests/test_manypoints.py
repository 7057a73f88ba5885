"""Four or more feature points on the main path: the rank rule, the least-squares reference
(robust mode), the pose target, paper mode's refusal, scenario files and the servo loop."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from visadapt import load_robot
from visadapt.errors import ScenarioError
from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.config import scenario_from_dict
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.experiments.scenarios.points import PoseTrajectory
from visadapt.laws.feature_rank import SingularGramMatrix, needs_least_squares, paper_law_singular, twist_rank
from visadapt.laws.robust import least_squares_inverse
from visadapt.laws.torque import null_space_damping, symmetric_solve
from visadapt.runtime.trajectories import Circle

SQUARE = [[0.06, 0.06, 0.1], [-0.06, 0.06, 0.1], [-0.06, -0.06, 0.1], [0.06, -0.06, 0.1]]
FOUR = [[0.0, 0.0, 0.1], [0.15, 0.0, 0.05], [0.0, 0.15, 0.0], [-0.15, 0.0, 0.05]]


def _arm(nv, features):
    return SimpleNamespace(nv=nv, n_features=len(features), features=np.array(features, float))


def test_the_rank_rule_follows_the_structure():
    assert twist_rank([[0, 0, 0.1]]) == 3
    assert twist_rank([[0, 0, 0.1], [0.1, 0, 0]]) == 5
    assert twist_rank([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]]) == 5  # collinear: exactly
    assert twist_rank(SQUARE) == 6
    assert not needs_least_squares(_arm(7, FOUR[:1])) and not needs_least_squares(_arm(7, FOUR[:3]))
    assert needs_least_squares(_arm(7, FOUR)) and needs_least_squares(_arm(6, SQUARE))
    assert needs_least_squares(_arm(7, [[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]]))  # 6 > 5
    assert needs_least_squares(_arm(3, FOUR[:2]))  # 4 rows, 3 joints
    assert paper_law_singular(_arm(7, SQUARE))  # Panda: 8 x 7 of rank 6
    assert not paper_law_singular(_arm(6, SQUARE))  # UR5: 8 x 6 of full column rank
    assert not paper_law_singular(_arm(7, FOUR[:3]))


def test_least_squares_inverse_on_exactly_rank_deficient_inputs():
    rng = np.random.default_rng(0)
    J = rng.standard_normal((8, 7))
    J[7] = J[6]  # two equal rows
    J[:, 3] = 0.0  # and a zero column: rank 6, exactly
    Jd, sigma = least_squares_inverse(J, 1e-6, 0.0)
    assert np.all(np.isfinite(Jd)) and sigma > 1e-3
    np.testing.assert_allclose(Jd, np.linalg.pinv(J), atol=1e-10)
    np.testing.assert_allclose(J @ Jd @ J, J, atol=1e-10)
    Z, s0 = least_squares_inverse(np.zeros((8, 7)), 1e-6, 1e-3)
    assert s0 == 0.0 and not Z.any() and Z.shape == (7, 8)
    damped = least_squares_inverse(J, 1e-6, 1e-3)[0]
    assert np.all(np.isfinite(damped)) and np.abs(damped - Jd).max() < 1e-2 * np.abs(Jd).max()


def test_the_null_space_damping_is_rank_revealing_on_an_exactly_singular_gram_matrix():
    """A wide J*^ of deficient rank (equal rows): J K J^T is exactly singular. The
    rank-revealing solve is the pseudo-inverse; D K^-1 J^T = 0 still."""
    rng = np.random.default_rng(1)
    J = rng.standard_normal((4, 7))
    J[3] = J[2]
    A = rng.standard_normal((7, 7))
    K = A @ A.T + 7 * np.eye(7)
    G = J @ K @ J.T
    b = G @ rng.standard_normal(4)
    x = symmetric_solve(G, b, True)
    np.testing.assert_allclose(x, np.linalg.pinv(G) @ b, rtol=1e-8, atol=1e-10)
    c = rng.standard_normal(4)
    Ds = null_space_damping(J, K, np.linalg.solve(K, J.T @ c), 0.0, True)
    assert np.all(np.isfinite(Ds)) and np.abs(Ds).max() < 1e-9 * np.abs(J.T @ c).max()
    s = rng.standard_normal(7)
    assert s @ null_space_damping(J, K, s, 0.0, True) >= -1e-9  # D >= 0


@pytest.fixture(scope="module")
def panda4():
    return arm_scenario(load_robot("panda", features=FOUR), duration=20.0)


def test_four_points_get_the_least_squares_reference_and_a_pose_target(panda4):
    assert panda4.robust.least_squares
    assert isinstance(panda4.trajectory.target, PoseTrajectory)
    one = arm_scenario(load_robot("panda", features=[[0.0, 0.0, 0.1]]), duration=2.0)
    assert not one.robust.least_squares and isinstance(one.trajectory.target, Circle)
    ctrl = panda4.controller("inverse-jacobian")
    assert ctrl.least_squares


def test_paper_mode_refuses_four_points_on_the_panda_before_running(panda4):
    sc = panda4.with_(mode="paper")
    with pytest.raises(SingularGramMatrix, match="--mode robust"):
        run(sc, "kinematic")
    from visadapt.cli import main as cli

    rc = cli.main(["run", "--robot", "panda", "--features", "4", "--mode", "paper", "--quiet",
                   "--no-plots", "--duration", "1"])
    assert rc == 2


def test_four_points_converge_with_the_kinematic_law(panda4):
    res = run(panda4, "kinematic")
    s = res.summary()
    assert res.status == "ok" and s["rms_error_last_5s_px"] < 1.0, s


@pytest.mark.slow
@pytest.mark.parametrize("law", ["inverse-jacobian", "transpose-jacobian"])
def test_four_points_converge_with_the_torque_laws(panda4, law):
    res = run(panda4.with_(duration=12.0), law)  # 0.34 px over the last 5 s (0.19 px at 20 s)
    s = res.summary()
    assert res.status == "ok" and s["rms_error_last_5s_px"] < 1.0, s


def test_scenario_files_with_four_points_and_empty_features():
    cfg = {"robot": {"name": "panda", "features": FOUR}, "run": {"duration": 2.0}}
    sc, _ = scenario_from_dict(cfg)
    assert sc.robust.least_squares and isinstance(sc.trajectory.target, PoseTrajectory)
    sc, _ = scenario_from_dict({**cfg, "trajectory": {"type": "circle"}})
    assert isinstance(sc.trajectory.target, Circle)
    with pytest.raises(ScenarioError, match="robot.features"):
        scenario_from_dict({"robot": {"name": "panda", "features": []}})


def test_the_servo_loop_with_four_points_is_the_simulator(panda4):
    from visadapt.servo import ServoLoop, run_servo
    from visadapt.sim import make_plant

    sc = panda4.with_(duration=2.0)
    ref = run(sc, "kinematic")
    servo = ServoLoop.from_scenario(sc, "kinematic")
    res = run_servo(servo, make_plant(sc.robot, servo.command_kind), sc.camera, sc.duration, sc.q0)
    assert res.status == ref.status == "ok"
    assert np.abs(res.x - ref.x).max() < 1e-9
    nominal = ServoLoop(sc.robot, sc.camera_estimated, "kinematic", target=sc.trajectory.target)
    assert nominal.setup.mode == "robust"
