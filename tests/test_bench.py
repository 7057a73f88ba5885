"""`visadapt bench --quick`: runs end to end and writes the documented JSON (no timing is
asserted: this machine's speed is not a test)."""

from __future__ import annotations

import argparse
import json

from visadapt import bench

STEP_KEYS = {"robot", "controller", "dof", "features", "median_us", "min_us", "max_us",
             "pinocchio_limit_us", "ratio"}
SIM_KEYS = {"case", "controller", "simulated_s", "wall_s", "realtime_factor"}


def test_quick_bench_cli_writes_the_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command", required=True)
    bench.add_parser(sub)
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
        assert row["pinocchio_limit_us"] > 0
        # (the table's numbers are rounded; the ratio is taken before rounding)
        ratio = row["median_us"] / row["pinocchio_limit_us"]
        assert abs(row["ratio"] - ratio) <= 0.05 * row["ratio"] + 0.01
    assert {r["robot"]: r["dof"] for r in steps}["chain12"] == 12
    assert {r["robot"]: r["features"] for r in steps}["panda_3pt"] == 3

    sims = data["simulations"]
    assert [(s["case"], s["controller"]) for s in sims] == [
        ("paper_3dof", law) for law in bench.LAWS] + [("panda_1khz", "inverse-jacobian")]
    for s in sims:
        assert SIM_KEYS <= set(s) and s["status"] == "ok"
        assert s["wall_s"] > 0 and s["realtime_factor"] > 0
    assert sims[-1]["control_period_s"] == 0.001

    assert sorted({r["dof"] for r in data["scaling_dof"]}) == [2, 7, 12]
    assert {r["features"] for r in data["scaling_features"] if r["robot"] == "panda"} == {1, 3, 8}


def test_chain_urdf_is_a_loadable_alternating_chain(tmp_path):
    import pinocchio as pin

    from visadapt.robot import load_robot

    robot = load_robot(bench.chain_urdf(5, str(tmp_path)), ee_frame="tool")
    assert robot.nv == 5 and len(robot.chain) == 5
    axes = [robot.model.joints[j].shortname() for j in robot.chain]
    assert axes == ["JointModelRZ", "JointModelRY", "JointModelRZ", "JointModelRY",
                    "JointModelRZ"]
    assert pin.crba(robot.model, robot.model.createData(), robot.neutral()).shape == (5, 5)
