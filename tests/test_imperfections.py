"""The MuJoCo plant's imperfections: each option changes the twin as its docstring states."""

from __future__ import annotations

import functools

import numpy as np
import pytest

pytest.importorskip("mujoco")

from visadapt import load_robot  # noqa: E402
from visadapt.cli.main import main  # noqa: E402
from visadapt.errors import InputError, ScenarioError  # noqa: E402
from visadapt.experiments.scenarios.config import scenario_from_dict  # noqa: E402
from visadapt.experiments.scenarios.generic import arm_scenario  # noqa: E402
from visadapt.experiments.servo_runs import make_any_plant, run_scenario  # noqa: E402
from visadapt.runtime.result import load  # noqa: E402
from visadapt.sim.imperfections import PlantImperfections, inertia_factors  # noqa: E402
from visadapt.sim.mujoco_plant import MujocoPlant  # noqa: E402


@functools.cache
def ur5():
    return load_robot("ur5", features=[[0.0, 0.0, 0.1]])


Q0 = [0.0, -1.2, 1.6, -1.9, -1.57, 0.0]


def _coast(imp, dq0, period=0.05, kind="torque", command=None):
    """The torque plant (no torque, gravity off) after ``period`` s from rest at Q0 with dq0."""
    robot = ur5()
    plant = MujocoPlant(robot, kind, torque_limits=False, imperfections=imp)
    plant.mj_model.opt.gravity[:] = 0.0
    plant.reset(robot.configuration(Q0), np.asarray(dq0, float))
    plant.hold(np.zeros(robot.nv) if command is None else command)
    plant.advance(period)
    return plant


def test_damping_decays_a_coasting_joint_at_the_rate_it_states():
    # the last joint alone spinning: its own inertia I, d dq/dt = -(c/I) dq
    dq0 = np.r_[np.zeros(5), 1.0]
    free = _coast(PlantImperfections(), dq0)
    damped = _coast(PlantImperfections(damping=0.01), dq0)
    assert free.dq[5] == pytest.approx(1.0, abs=1e-6)
    M, _ = damped.dynamics(damped.q, np.zeros(6))
    inv = np.linalg.inv(M)  # coupling: joint 6's velocity decays by exp(-c (M^-1)_66 t)
    assert damped.dq[5] == pytest.approx(np.exp(-0.01 * inv[5, 5] * 0.05), rel=2e-3)


def test_armature_adds_to_the_mass_matrix_diagonal():
    robot = ur5()
    q = robot.configuration(Q0)
    M0, b0 = MujocoPlant(robot).dynamics(q, np.zeros(6))
    M1, b1 = MujocoPlant(robot, imperfections=PlantImperfections(armature=0.3)).dynamics(q, np.zeros(6))
    assert np.allclose(M1 - M0, 0.3 * np.eye(6), atol=1e-12)
    assert np.allclose(b1, b0)


def test_dry_friction_holds_a_joint_below_it_and_not_above():
    robot = ur5()
    tau = np.r_[np.zeros(5), 0.5]
    held = _coast(PlantImperfections(friction=1.0), np.zeros(6), command=tau)
    moved = _coast(PlantImperfections(friction=0.1), np.zeros(6), command=tau)
    free = _coast(PlantImperfections(), np.zeros(6), command=tau)
    # 0.5 N m < 1 N m of friction: held (MuJoCo's friction constraint is soft: a slow creep)
    assert abs(held.dq[5]) < 0.05 * abs(free.dq[5])
    assert 0.5 * free.dq[5] < moved.dq[5] < 0.9 * free.dq[5]  # 0.5 - 0.1 N m accelerates it
    assert robot.nv == 6


def test_inertia_error_scales_masses_and_inertias_within_the_fraction_seeded():
    robot = ur5()
    base = MujocoPlant(robot).mj_model
    a = MujocoPlant(robot, imperfections=PlantImperfections(inertia_error=0.3, seed=4)).mj_model
    b = MujocoPlant(robot, imperfections=PlantImperfections(inertia_error=0.3, seed=4)).mj_model
    c = MujocoPlant(robot, imperfections=PlantImperfections(inertia_error=0.3, seed=5)).mj_model
    moving = base.body_mass > 0
    ratio = a.body_mass[moving] / base.body_mass[moving]
    assert np.all((ratio >= 0.7) & (ratio <= 1.3)) and np.ptp(ratio) > 0.05
    assert np.array_equal(a.body_mass, b.body_mass) and not np.array_equal(a.body_mass, c.body_mass)
    fm, fi = inertia_factors(a.nbody - 1, 0.3, 4)
    assert np.allclose(a.body_inertia[1:], base.body_inertia[1:] * fi[:, None])
    assert np.allclose(a.body_mass[1:], base.body_mass[1:] * fm)
    q = robot.configuration(Q0)
    M0, _ = MujocoPlant(robot).dynamics(q, np.zeros(6))
    M1, _ = MujocoPlant(robot, imperfections=PlantImperfections(inertia_error=0.3, seed=4)).dynamics(q, np.zeros(6))
    assert 0.01 < np.abs(M1 - M0).max() / np.abs(M0).max() < 0.3
    assert np.all(np.linalg.eigvalsh(M1) > 0)


def test_servo_lag_reaches_the_velocity_plant_of_either_engine():
    robot = ur5()
    imp = PlantImperfections(servo_lag=0.2)
    for name in ("pinocchio", "mujoco"):
        plant = make_any_plant(name, robot, "velocity", imperfections=imp)
        assert plant.describe()["servo_time_constant_s"] == 0.2
        plant.reset(robot.configuration(Q0), np.zeros(6))
        plant.hold(np.full(6, 0.1))
        plant.advance(0.2)  # one time constant: 1 - 1/e of the command
        assert plant.dq == pytest.approx(np.full(6, 0.1 * (1 - np.exp(-1))), rel=3e-3)
    with pytest.raises(InputError, match="MuJoCo plant"):
        make_any_plant("pinocchio", robot, "torque", imperfections=PlantImperfections(damping=1.0))


@pytest.mark.parametrize("bad, match", [
    (dict(damping=-1.0), "damping"), (dict(inertia_error=0.95), r"inertia_error.*\[0, 0.9\]"),
    (dict(servo_lag=float("nan")), "servo_lag"), (dict(seed=-2), "seed")])
def test_bad_imperfections_are_one_line_errors(bad, match):
    with pytest.raises(InputError, match=match):
        PlantImperfections(**bad)


def test_scenario_plant_section_and_cli_flags(tmp_path, capsys):
    _, opts = scenario_from_dict({"robot": {"name": "ur5"}, "plant": {
        "damping": 2.0, "inertia_error": 0.3, "seed": 3, "servo_lag": 0.1}})
    assert opts["plant"] == {"damping": 2.0, "inertia_error": 0.3, "seed": 3, "servo_lag": 0.1}
    with pytest.raises(ScenarioError, match="plant.inertia_error"):
        scenario_from_dict({"robot": {"name": "ur5"}, "plant": {"inertia_error": 2.0}})
    with pytest.raises(ScenarioError, match="plant"):
        scenario_from_dict({"robot": {"name": "ur5"}, "plant": {"stiction": 2.0}})
    rc = main(["run", "--robot", "ur5", "--plant", "mujoco", "--controller", "transpose-jacobian",
               "--duration", "0.1", "--quiet", "--no-plots", "--out", str(tmp_path / "a"),
               "--plant-damping", "1.5", "--plant-inertia-error", "0.3", "--plant-seed", "2"])
    assert rc == 0
    plant = load(str(tmp_path / "a" / "transpose-jacobian")).metadata["plant"]
    assert plant["imperfections"]["damping"] == 1.5 and plant["imperfections"]["seed"] == 2
    rc = main(["run", "--robot", "ur5", "--controller", "kinematic", "--duration", "0.2",
               "--quiet", "--no-plots", "--out", str(tmp_path / "b"), "--plant-friction", "1"])
    assert rc == 2 and "add --plant mujoco" in capsys.readouterr().err


def test_cli_servo_lag_reaches_the_kinematic_law_on_the_pinocchio_plant(tmp_path):
    """``visadapt run --servo-lag T`` (the default Pinocchio plant): the kinematic law drives a
    lagged velocity servo, the torque law its torque plant, both recorded in the result; with
    ``--servo-time-constant`` the kinematic law leads that lag (the torque laws ignore it)."""
    from visadapt.cli.main import main
    from visadapt.sim import load

    rc = main(["run", "--robot", "paper_3dof", "--controller", "all",
               "--duration", "0.1", "--servo-lag", "0.05", "--servo-time-constant", "0.05",
               "--no-plots", "--quiet",
               "--out", str(tmp_path)])
    assert rc in (0, 3)
    lagged = load(str(tmp_path / "kinematic")).metadata
    assert lagged["plant"] == {"kind": "velocity", "servo_time_constant_s": 0.05}
    assert lagged["servo_lead_s"] == 0.05
    torque = load(str(tmp_path / "inverse-jacobian")).metadata
    assert torque["plant"]["kind"] == "torque" and "servo_lead_s" not in torque


#: the UR5's plant of docs/robust.md's "Plants the model lacks" (scripts/doc_sections/plants.py:
#: damping 0.1 s and friction 5 % of its 28 N m wrist drives, armature 0.1 kg m^2 x 150 / 87)
UR5_PLANT = dict(damping=2.8, armature=0.17, friction=1.4, inertia_error=0.3, seed=0, servo_lag=0.2)


@functools.cache
def _perturbed(kind: str, friction: float = 1.4, lead: float = 0.0):
    """5 s of the CLI's UR5 scenario (robust mode, its wrong estimates, the 40 px circle blended
    in) with law ``kind`` on the perturbed twin; ``lead``: the servo lag declared [s]."""
    sc = arm_scenario(ur5(), duration=5.0).with_(servo_time_constant=lead)
    imp = PlantImperfections(**{**UR5_PLANT, "friction": friction})
    return run_scenario(sc, kind, plant="mujoco", imperfections=imp)


@pytest.mark.slow
def test_a_torque_law_converges_on_the_perturbed_twin():
    res = _perturbed("transpose-jacobian")
    assert res.status == "ok" and res.metadata["plant"]["imperfections"] == UR5_PLANT
    e = res.error_norm
    assert 1.0 < e.max() < 3.0  # the start transient as the circle blends in (1.8 px)
    assert e[res.t >= 4.5].max() < 0.45 * e.max()  # and falling (0.6 px at 5 s)


@pytest.mark.slow
def test_the_kinematic_law_converges_on_the_lagging_servo_with_and_without_dry_friction():
    """The lag declared, the servo's drive tracks the law's commands and the error falls, dry
    friction or not (its integral action rejects the friction: tests/test_lagged_drive.py)."""
    smooth = _perturbed("kinematic", friction=0.0, lead=0.2)
    rough = _perturbed("kinematic", lead=0.2)
    assert smooth.status == rough.status == "ok" and smooth.metadata["servo_lead_s"] == 0.2
    e = smooth.error_norm
    assert e.max() < 2.5 and e[-1] < 0.45 * e.max()  # 1.6 px, then 0.54 px at 5 s
    assert rough.error_norm.max() < 1.1 * e.max() and rough.error_norm[-1] < 0.45 * e.max()
