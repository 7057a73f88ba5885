"""`visadapt bench`: its Pinocchio baseline makes exactly the Pinocchio calls of one step
(counted here by wrapping every function of the pinocchio module), and `--quick` runs end to
end and writes the documented JSON (no timing is asserted: this machine's speed is not a
test)."""

from __future__ import annotations

import argparse
import functools
import json
from collections import Counter

import numpy as np
import pinocchio as pin
import pytest
from conftest import user_offset_dynamics

from visadapt.cli import bench as bench_cli
from visadapt.experiments.bench import run as bench
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.experiments.scenarios.paper import paper_scenario
from visadapt.model.robot import load_robot

STEP_KEYS = {"robot", "controller", "dof", "features", "median_us", "min_us", "max_us",
             "pinocchio_us", "ratio", "pinocchio_calls"}
JJ, KR, TR = "computeJointJacobians", "computeJointKinematicRegressor", "computeJointTorqueRegressor"


@pytest.fixture
def pin_calls(monkeypatch):
    """Every function of the pinocchio module wrapped to count its calls (by name); the
    counter is cleared by the test between the counted blocks."""
    counts = Counter()
    for name, fn in list(vars(pin).items()):
        if name.startswith("_") or isinstance(fn, type) or not callable(fn):
            continue

        def wrapped(*args, _name=name, _fn=fn, **kwargs):
            counts[_name] += 1
            return _fn(*args, **kwargs)

        monkeypatch.setattr(pin, name, wrapped)
    return counts


def _ur5_user_pi0():
    sc = arm_scenario(load_robot("ur5"))
    dyn, a = user_offset_dynamics(sc.robot)
    return sc.with_(dynamics=dyn, a_d=a, a_d_hat0=0.5 * a)


#: (case, builder, controller options, the Pinocchio calls of a torque-law step)
COUNT_CASES = {
    "paper-split-gravity": (paper_scenario, {}, {JJ: 1, KR: 1, TR: 3}),
    "panda-robust": (lambda: bench._panda_scenario(1), {}, {JJ: 1, KR: 1, TR: 2}),
    "panda-3pt-posture": (lambda: bench._panda_scenario(3), {"posture_gain": 1.0},
                          {JJ: 1, KR: 1, TR: 2, "difference": 1}),
    "ur5-user-pi0": (_ur5_user_pi0, {}, {JJ: 1, KR: 1, TR: 2}),
    "kinova": (lambda: arm_scenario(load_robot("kinova")), {}, {JJ: 1, KR: 1, TR: 2}),
    "panda-tree-non-fused": (lambda: arm_scenario(load_robot("panda", lock=[])), {},
                             {JJ: 1, TR: 2}),
}


@functools.cache
def _scenario(case):
    return COUNT_CASES[case][0]()


@pytest.mark.parametrize("backend", ["numpy", "numba"])
@pytest.mark.parametrize("law", bench.LAWS)
@pytest.mark.parametrize("case", list(COUNT_CASES))
def test_baseline_makes_exactly_the_pinocchio_calls_of_one_step(pin_calls, case, law, backend):
    _, options, torque_calls = COUNT_CASES[case]
    sc = _scenario(case)
    ctrl = sc.controller(law, backend=backend, **options)
    t, inputs = bench.step_inputs(sc)
    ctrl.start(0.0, q=inputs["q"], x=inputs["x"], x_d=sc.trajectory(0.0)[0])
    baseline = bench.pinocchio_baseline(ctrl, t, inputs)
    pin_calls.clear()
    ctrl.step(t, **inputs)
    step_calls = Counter(pin_calls)
    pin_calls.clear()
    baseline()
    assert Counter(pin_calls) == step_calls
    expected = dict(torque_calls) if ctrl.uses_dynamics else {
        k: v for k, v in torque_calls.items() if k != TR}
    assert dict(step_calls) == expected
    # the bench's own counter agrees (it checks every row with it)
    with bench.count_pinocchio_calls() as counted:
        ctrl.step(t, **inputs)
    assert dict(counted) == expected


def test_bench_refuses_a_baseline_that_misses_a_call(monkeypatch):
    sc = paper_scenario()

    def short(ctrl, t, inputs):  # computeJointJacobians only: misses the kinematic regressor
        model = ctrl.image.robot.model
        data = model.createData()
        return lambda: pin.computeJointJacobians(model, data, inputs["q"])

    monkeypatch.setattr(bench, "pinocchio_baseline", short)
    with pytest.raises(RuntimeError, match="baseline out of date"):
        bench.pinocchio_us(sc, "kinematic", repeat=5)


def test_step_inputs_are_the_step_keywords():
    sc = paper_scenario()
    t, inputs = bench.step_inputs(sc)
    assert set(inputs) == {"q", "dq", "x", "dx", "x_d", "dx_d", "ddx_d"}
    ctrl = bench.started_controller(sc, "inverse-jacobian", backend="numpy")
    assert ctrl.backend == "numpy" and ctrl.started
    assert np.all(np.isfinite(ctrl.step(t, **inputs).command))
SIM_KEYS = {"case", "controller", "simulated_s", "wall_s", "realtime_factor"}


def test_quick_bench_cli_writes_the_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command", required=True)
    bench_cli.add_parser(sub)
    args = parser.parse_args(["bench", "--quick", "--quiet", "--json", str(out)])
    assert args.func(args) == 0
    printed = capsys.readouterr().out
    assert "controller step" in printed and "simulations" in printed

    data = json.loads(out.read_text())
    assert set(data) >= {"steps", "simulations", "scaling_dof", "scaling_features", "machine"}
    steps = data["steps"]
    assert {(r["robot"], r["controller"]) for r in steps} == {
        (robot, law) for robot in ("paper_3dof", "ur5", "panda", "panda_3pt", "chain12")
        for law in bench.LAWS}
    for row in steps + data["scaling_dof"] + data["scaling_features"]:
        assert STEP_KEYS <= set(row)
        assert row["min_us"] <= row["median_us"] <= row["max_us"]
        assert row["pinocchio_us"] > 0
        assert row["pinocchio_calls"][JJ] == 1
        torque = row["controller"] != "kinematic"
        assert row["pinocchio_calls"].get(TR, 0) == (
            (3 if row["robot"] == "paper_3dof" else 2) if torque else 0)
        # (the table's numbers are rounded; the ratio is taken before rounding)
        ratio = row["median_us"] / row["pinocchio_us"]
        assert abs(row["ratio"] - ratio) <= 0.05 * row["ratio"] + 0.01
    assert {r["robot"]: r["dof"] for r in steps}["chain12"] == 12
    assert {r["robot"]: r["features"] for r in steps}["panda_3pt"] == 3
    if data["machine"]["backend"] == "numba":  # the numpy backend timed alongside
        assert all(r["numpy_median_us"] > 0 for r in steps)

    sims = data["simulations"]
    mujoco = [("panda_servo_mujoco", "inverse-jacobian")] if _has_mujoco() else []
    assert [(s["case"], s["controller"]) for s in sims] == [
        ("paper_3dof", law) for law in bench.LAWS] + [("panda_1khz", "inverse-jacobian")] + mujoco
    for s in sims:
        assert SIM_KEYS <= set(s) and s["status"] == "ok"
        assert s["wall_s"] > 0 and s["realtime_factor"] > 0
    assert sims[3]["control_period_s"] == sims[-1]["control_period_s"] == 0.001

    servo = data["servo"]  # the servo loop's cost over a bare loop, both laws, with and without
    assert [(r["controller"], r["compensation"]) for r in servo] == [  # the compensation
        (law, on) for law in ("inverse-jacobian", "kinematic") for on in (True, False)]
    for r in servo:
        assert r["update_us"] > 0 and r["step_us"] > r["trusted_step_us"] > 0
        assert abs(r["overhead_us"] - (r["update_us"] - r["step_us"])) < 0.02
    assert "servo loop update" in printed

    assert data["realtime"] == [{"case": "franky_sim_1khz", "skipped": bench.QUICK_SKIP}]
    assert "python -m visadapt.experiments.bench.realtime" in printed  # said, not silently absent
    assert sorted({r["dof"] for r in data["scaling_dof"]}) == [2, 7, 12]
    assert {r["features"] for r in data["scaling_features"] if r["robot"] == "panda"} == {1, 3, 8}


def _has_mujoco() -> bool:
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return False
    return True


def test_chain_urdf_is_a_loadable_alternating_chain(tmp_path):
    import pinocchio as pin

    from visadapt.model.robot import load_robot

    robot = load_robot(bench.chain_urdf(5, str(tmp_path)), ee_frame="tool")
    assert robot.nv == 5 and len(robot.chain) == 5
    axes = [robot.model.joints[j].shortname() for j in robot.chain]
    assert axes == ["JointModelRZ", "JointModelRY", "JointModelRZ", "JointModelRY",
                    "JointModelRZ"]
    assert pin.crba(robot.model, robot.model.createData(), robot.neutral()).shape == (5, 5)
