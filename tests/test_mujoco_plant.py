"""MuJoCo as the plant: the same URDF as a rigid-body twin (extra 'mujoco')."""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("mujoco")

from visadapt import load_robot  # noqa: E402
from visadapt.cli.main import main  # noqa: E402
from visadapt.errors import InputError  # noqa: E402
from visadapt.experiments.scenarios.base import run  # noqa: E402
from visadapt.experiments.scenarios.generic import arm_scenario  # noqa: E402
from visadapt.servo import ServoLoop, run_servo  # noqa: E402
from visadapt.sim.mujoco_plant import MujocoPlant, twin_urdf  # noqa: E402


@functools.cache
def arm(name):
    robot = load_robot(name, features=[[0.0, 0.0, 0.1]])
    return robot, arm_scenario(robot, duration=20.0)


@pytest.mark.parametrize("name", ["panda", "ur5", "xarm7", "kinova"])
def test_twin_mass_matrix_and_bias_forces_match_pinocchio(name):
    robot, _ = arm(name)
    plant = MujocoPlant(robot)
    eM, eb = plant.agreement(samples=10, seed=1)
    assert eM <= 1e-12 and eb <= 1e-12
    q = robot.random_configuration(np.random.default_rng(5))  # and the check can fail:
    M, _ = plant.dynamics(q, np.zeros(robot.nv))
    Mp = pin.crba(robot.model, robot.model.createData(), q)
    assert np.abs(M - (np.triu(Mp) + np.triu(Mp, 1).T)).max() < 1e-12 * np.abs(M).max()
    heavier = robot.model.copy()
    heavier.inertias[2].mass *= 1.01
    assert np.abs(pin.crba(heavier, heavier.createData(), q) - Mp).max() > 1e-6


def test_twin_urdf_has_no_geometry_damping_or_locked_joints():
    robot, _ = arm("panda")
    text = twin_urdf(robot)
    assert "<visual" not in text and "<collision" not in text and "<dynamics" not in text
    assert 'inertiafromgeom="false"' in text and 'balanceinertia="false"' in text
    plant = MujocoPlant(robot)
    assert plant.mj_model.nv == robot.nv == 7  # the fingers are fixed


def test_continuous_joints_map_to_hinge_angles():
    robot, _ = arm("kinova")
    plant = MujocoPlant(robot)
    q = robot.random_configuration(np.random.default_rng(2))
    plant.reset(q, np.zeros(robot.nv))
    assert np.allclose(plant.q, q, atol=1e-12)


@pytest.mark.parametrize("kind", ["inverse-jacobian", "transpose-jacobian", "kinematic"])
def test_laws_on_mujoco_agree_with_the_pinocchio_plant(kind):
    robot, sc = arm("panda")
    sc = sc.with_(duration=3.0)
    ref = run(sc, kind)
    cmd = "velocity" if kind == "kinematic" else "torque"
    res = run(sc, kind, plant=MujocoPlant(robot, cmd))
    assert res.status == ref.status == "ok"
    assert np.abs(res.x - ref.x).max() < 1e-6
    assert res.metadata["plant"]["engine"].startswith("mujoco")


CONVERGING = [("panda", "inverse-jacobian"), ("panda", "transpose-jacobian"),
              ("panda", "kinematic"), ("ur5", "inverse-jacobian"), ("ur5", "transpose-jacobian"),
              ("ur5", "kinematic"), ("xarm7", "inverse-jacobian"), ("xarm7", "kinematic")]


@pytest.mark.slow
@pytest.mark.parametrize("name, kind", CONVERGING)
def test_default_scenarios_converge_on_mujoco(name, kind):
    robot, sc = arm(name)
    sc = sc.with_(duration=13.0)  # 0.26-0.53 px over its last 5 s (0.30-0.32 on the Panda)
    cmd = "velocity" if kind == "kinematic" else "torque"
    servo = ServoLoop.from_scenario(sc, kind)
    res = run_servo(servo, MujocoPlant(robot, cmd), sc.camera, sc.duration, sc.q0)
    assert res.status == "ok", res.status
    assert res.summary()["rms_error_last_5s_px"] < 1.0


def test_lagged_velocity_servo_on_mujoco_tracks_the_command():
    robot, _ = arm("ur5")
    plant = MujocoPlant(robot, "velocity", servo_time_constant=0.01)
    q0 = robot.configuration([0.0, -1.2, 1.6, -1.9, -1.57, 0.0])
    plant.reset(q0, np.zeros(robot.nv))
    cmd = np.full(robot.nv, 0.2)
    plant.hold(cmd)
    plant.advance(0.01)
    # the lag's exact step (the drive's bandwidth bound by the 1 ms step here: w T = 1)
    assert np.allclose(plant.dq, cmd * (1 - np.exp(-1.0)), rtol=1e-3)  # (M, bias held per step)
    for _ in range(20):
        plant.advance(0.01)
    assert np.allclose(plant.dq, cmd, rtol=1e-3)


def test_mujoco_plant_errors_name_the_problem():
    robot, _ = arm("panda")
    with pytest.raises(InputError, match="kind"):
        MujocoPlant(robot, "position")
    with pytest.raises(InputError, match="inertia"):
        MujocoPlant(load_robot("paper_3dof"))  # its links have point-mass inertias
    locked = load_robot("panda", q_lock=np.r_[np.zeros(7), 0.02, 0.02])
    with pytest.raises(InputError, match="locks joint 'panda_finger_joint1' at its zero"):
        MujocoPlant(locked)


def test_cli_runs_on_mujoco(tmp_path, capsys):
    rc = main(["run", "--robot", "ur5", "--plant", "mujoco", "--controller", "kinematic",
               "--duration", "0.5", "--quiet", "--no-plots", "--out", str(tmp_path)])
    assert rc == 0 and (tmp_path / "kinematic" / "summary.json").exists()
    assert "kinematic" in capsys.readouterr().out


def test_cli_camera_realism_on_mujoco_is_the_pinocchio_plants(tmp_path, capsys):
    """--noise-px, --camera-hz and --latency-frames act on --plant mujoco as on the Pinocchio
    plant (the same seeded camera on the same rigid-body model: the same run, to the saved
    records' float32 rounding), and a sensor model beside a vision setting is refused."""
    flags = ["--robot", "ur5", "--controller", "inverse-jacobian", "--duration", "0.2",
             "--noise-px", "0.5", "--camera-hz", "30", "--latency-frames", "1", "--quiet",
             "--no-plots"]
    from visadapt.sim import SensorModel, SimulationResult

    runs = {}
    for plant in ("mujoco", "pinocchio"):
        assert main(["run", *flags, "--plant", plant, "--out", str(tmp_path / plant)]) == 0
        runs[plant] = SimulationResult.load(str(tmp_path / plant / "inverse-jacobian"))
    mj, pn = runs["mujoco"], runs["pinocchio"]
    assert mj.metadata["plant"]["engine"].startswith("mujoco")
    assert np.abs(mj.x - pn.x).max() < 1e-3 and np.abs(mj.x_meas - pn.x_meas).max() < 1e-3
    assert np.nanmax(np.abs(mj.x_meas - mj.x)) > 0.5  # the noise (and the frame's age) act
    from visadapt.experiments.servo_runs import run_scenario

    _, sc = arm("panda")
    with pytest.raises(InputError, match="detector"):
        run_scenario(sc.with_(duration=0.1), "kinematic", plant="mujoco", vision="aruco",
                     sensors=SensorModel(noise_px=0.5))

@pytest.mark.slow
def test_on_robot_script_measures_what_the_readme_reports(tmp_path):
    pytest.importorskip("cv2")
    import json
    import os
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, os.path.join(root, "scripts", "on_robot.py"), "--quick",
                          "--json", str(tmp_path / "r.json")], capture_output=True, text=True,
                         timeout=600, cwd=tmp_path, env=dict(
                             os.environ, MPLBACKEND="Agg", PYTHONPATH=os.pathsep.join(
                                 [os.path.join(root, "src"), os.environ.get("PYTHONPATH", "")])))
    assert out.returncode == 0, out.stderr[-2000:]
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["dynamics"]["panda"]["mass_matrix_rel"] < 1e-12
    assert all(r["max_difference_px"] < 1e-6 for r in report["plants"])
    assert all(r["status"] == "ok" for r in report["vision"])
