"""Any arm with no tuning: defaults (start, camera, trajectory, gains), closed-loop runs on
several example-robot-data arms, `visadapt run` and TOML scenario files."""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest

from visadapt.cli.main import main
from visadapt.errors import InputError, ScenarioError
from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.config import load_scenario_file
from visadapt.experiments.scenarios.generic import arm_scenario, configuration_for_image
from visadapt.model.catalog import PAPER_3DOF_URDF
from visadapt.model.robot import load_robot
from visadapt.runtime.trajectories import check_in_image

ARMS = ["paper_3dof", "panda", "ur5", "ur10", "kinova"]


def build(name, **kw):
    feats = None if name == "paper_3dof" else [[0.0, 0.0, 0.1]]
    return arm_scenario(load_robot(name, features=feats), **kw)


@pytest.mark.parametrize("name", ARMS)
def test_defaults_are_feasible(name):
    sc = build(name, duration=10.0, start_offset_px=30.0)
    r, cam = sc.robot, sc.camera
    x0 = cam.project(r.feature_positions(sc.q0))
    assert np.all(cam.in_image(x0, margin=50))
    check_in_image(sc.trajectory, cam, sc.duration)  # raises if it leaves the image
    assert 1.2 <= float(cam.depth(r.feature_positions(sc.q0))[0]) <= 7.0
    G = sc.gains.matrices(r.nv, 2 * r.n_features, sc.dynamics.p, sc.image.m1, sc.image.m2)
    for key in ("K", "Gamma_d", "Gamma_z", "Gamma_perp"):
        M = getattr(G, key)
        assert np.all(np.isfinite(M)) and np.linalg.eigvalsh(M).min() > 0
    # the estimates are wrong, as promised
    assert np.linalg.norm(sc.a_z_hat0 - sc.a_z) > 0.01 * np.linalg.norm(sc.a_z)
    assert np.allclose(sc.a_d_hat0, 0.5 * sc.a_d)


@pytest.mark.parametrize("name", ARMS)
def test_kinematic_scheme_converges_on_every_arm(name):
    sc = build(name, duration=12.0, start_offset_px=30.0, control_period=0.002,
               integrator_step=0.002)
    res = run(sc, "kinematic")
    s = res.summary()
    assert res.status == "ok", res.status
    assert s["task_initial_error_px"] == pytest.approx(30.0, abs=0.5)
    assert s["rms_error_last_5s_px"] < 1.0


@pytest.mark.parametrize("law", ["inverse-jacobian", "transpose-jacobian"])
@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_torque_laws_converge_within_limits(name, law):
    sc = build(name, duration=20.0, start_offset_px=40.0)
    res = run(sc, law)
    s = res.summary()
    assert res.status == "ok", res.status
    assert s["rms_error_last_5s_px"] < 1.0
    limits = sc.robot.model.effortLimit
    assert s["torque_saturation_events"] == 0
    assert np.all(np.array(s["max_abs_torque"]) <= limits + 1e-9)


def test_configuration_for_image_reaches_the_target():
    r = load_robot("panda", features=[[0, 0, 0.1]])
    sc = arm_scenario(r)
    x0 = sc.camera.project(r.feature_positions(sc.q0)).ravel()
    q, resid = configuration_for_image(r, sc.camera, x0 + [60.0, -30.0], sc.q0)
    assert resid < 0.05
    np.testing.assert_allclose(sc.camera.project(r.feature_positions(q)).ravel(), x0 + [60, -30], atol=0.05)


# -- visadapt run -------------------------------------------------------------------------------


def test_cli_run_robot_and_urdf(tmp_path, capsys):
    rc = main(["run", "--robot", "ur5", "--controller", "kinematic", "--duration", "2", "--out",
               str(tmp_path / "ur5"), "--quiet"])
    assert rc == 0
    s = json.loads((tmp_path / "ur5" / "kinematic" / "summary.json").read_text())
    assert s["robot"] == "ur5" and s["status"] == "ok" and s["law_mode"] == "robust"
    assert (tmp_path / "ur5" / "kinematic" / "errors.png").exists()
    rc = main(["run", "--urdf", PAPER_3DOF_URDF, "--ee-frame", "tip", "--controller", "inverse-jacobian",
               "--duration", "1", "--mode", "paper", "--out", str(tmp_path / "arm"), "--no-plots", "--quiet"])
    s = json.loads((tmp_path / "arm" / "inverse-jacobian" / "summary.json").read_text())
    assert rc == (4 if s["status"].startswith("aborted") else 0)  # the exit code tells (outcome)
    assert s["law_mode"] == "paper" and s["max_abs_torque"] is not None


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run"], "give one of --robot NAME, --urdf PATH or --scenario FILE.toml"),
        (["run", "--urdf", "x.urdf"], "--urdf needs --ee-frame"),
        (["run", "--robot", "robby"], "unknown robot 'robby'"),
        (["run", "--robot", "ur5", "--ee-frame", "hand"], "frame 'hand' not found; frames in the model:"),
        (["run", "--robot", "ur5", "--lock", "finger"], "joint 'finger' not found"),
        (["run", "--robot", "ur5", "--features", "1,2"], "--features: expected 3 comma-separated numbers"),
        (["run", "--robot", "ur5", "--features", "0"], "--features: N must be >= 1"),
        (["run", "--scenario", "nope.toml"], "scenario file not found"),
        (["run", "--urdf", "missing.urdf", "--ee-frame", "tip"], "URDF file not found: 'missing.urdf'"),
    ],
)
def test_cli_run_errors_are_one_line(argv, message, capsys):
    rc = main(argv + ["--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


# -- scenario files -------------------------------------------------------------------------------


GOOD = """
[robot]
name = "ur5"
features = [[0.0, 0.0, 0.1]]

[camera]
eye = [1.6, 0.8, 0.9]
fx = 700.0

[unknowns]
camera = "declared"
rotation_known = true
kinematics = ["wrist_3_joint", "tool0"]

[estimates]
seed = 3
dynamics = "zero"

[controller]
kind = "kinematic"
mode = "robust"
[controller.gains]
alpha = 8.0

[trajectory]
type = "ellipse"
radii = [40.0, 25.0]
period = 5.0

[run]
duration = 2.0
control_period = 0.002
integrator_step = 0.002
"""


def test_scenario_file_round_trip(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(GOOD)
    sc, opts = load_scenario_file(str(path))
    assert opts["controllers"] == ["kinematic"] and sc.gains.alpha == 8.0
    assert sc.camera.fx == 700.0 and np.allclose(sc.camera.position, [1.6, 0.8, 0.9])
    assert "fx" in sc.image.camera.names and not np.any(sc.a_d_hat0)
    assert sc.control_period == 0.002
    rc = main(["run", "--scenario", str(path), "--out", str(tmp_path / "o"), "--no-plots", "--quiet"])
    assert rc == 0
    assert json.loads((tmp_path / "o" / "kinematic" / "summary.json").read_text())["status"] == "ok"


def test_scenario_file_default_trajectory_takes_the_files_period():
    # the default circle (one point, no type) moves at trajectory.period (default 6 s), not at
    # the control period
    from visadapt.experiments.scenarios.config import scenario_from_dict

    for table, period in (({}, 6.0), ({"period": 4.0}, 4.0), ({"type": "circle", "period": 5.0}, 5.0)):
        sc, _ = scenario_from_dict({"robot": {"name": "panda"}, "trajectory": table,
                                    "run": {"control_period": 0.002}})
        assert sc.trajectory.target.period == period, table


@pytest.mark.parametrize(
    "patch, key, message",
    [
        ("[bogus]\nx = 1\n", "bogus", "unknown section"),
        ("[camera]\nfxx = 3\n", "camera.fxx", "unknown key"),
        ("[camera]\nfx = -3\n", "camera.fx", "must be > 0"),
        ("[camera]\nfx = 'big'\n", "camera.fx", "must be a number"),
        ("[camera]\neye = [1, 2]\n", "camera.eye", "must have 3 numbers"),
        ("[controller]\nkind = 'pid'\n", "controller.kind", "got 'pid'"),
        ("[controller]\nmode = 'fast'\n", "controller.mode", "got 'fast'"),
        ("[trajectory]\ntype = 'minimum-jerk'\n", "trajectory.goal", "required"),
        ("[unknowns]\nkinematics = 3\n", "unknowns.kinematics", "got 3"),
        ("[run]\ntiming = 'eventually'\n", "run.timing", "got 'eventually'"),
        ("[controller.gains]\nbeta = 1\n", "controller.gains.beta", "unknown key"),
        ("[controller.gains]\nK = -1\n", "controller.gains", "positive definite"),
    ],
)
def test_scenario_file_errors_name_the_key(tmp_path, patch, key, message):
    path = tmp_path / "bad.toml"
    path.write_text('[robot]\nname = "ur5"\n' + textwrap.dedent(patch))
    with pytest.raises(ScenarioError) as e:
        load_scenario_file(str(path))
    assert e.value.key == key and message in str(e.value)


def test_scenario_file_robot_section_required(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[camera]\nfx = 800\n")
    with pytest.raises(ScenarioError, match="give exactly one of 'name' or 'urdf'"):
        load_scenario_file(str(path))
    path.write_text("[robot\nname=")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario_file(str(path))
    assert issubclass(ScenarioError, InputError)
