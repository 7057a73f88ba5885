"""The numbers of docs/servo.md's physics-engine and detector tables, measured.

1. MuJoCo twin vs Pinocchio: mass matrix and bias forces on random states (relative error);
2. per arm and law, the default 20 s scenario on visadapt's plant and on MuJoCo (through the
   ServoLoop): RMS over the last 5 s, the largest image difference between the two, the
   MuJoCo run's wall time;
3. Panda through the rendered ArUco marker at 30 Hz with one frame of latency: RMS (truth
   from the true projection) and the detector's accuracy;
4. the servo loop's cost per update over a bare loop on the controller.

    python scripts/on_robot.py [--quick] [--json FILE]
"""

import argparse
import json
import time

import numpy as np

from visadapt import load_robot
from visadapt.experiments.bench.servo import servo_overhead
from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.experiments.servo_runs import run_scenario
from visadapt.servo import ServoLoop, run_servo
from visadapt.sim.mujoco_plant import MujocoPlant

LAWS = ("inverse-jacobian", "transpose-jacobian", "kinematic")
parser = argparse.ArgumentParser()
parser.add_argument("--quick", action="store_true", help="Panda only, 8 s runs")
parser.add_argument("--json", default=None)
args = parser.parse_args()
arms = ("panda",) if args.quick else ("panda", "ur5", "xarm7")
duration = 8.0 if args.quick else 20.0
report = {"dynamics": {}, "plants": [], "vision": [], "overhead": []}

for name in arms:
    robot = load_robot(name, features=[[0.0, 0.0, 0.1]])
    eM, eb = MujocoPlant(robot).agreement(samples=50)
    report["dynamics"][name] = {"mass_matrix_rel": eM, "bias_rel": eb}
    print(f"{name}: MuJoCo vs Pinocchio, max relative error over 50 states: M {eM:.1e}, "
          f"bias {eb:.1e}")
    sc = arm_scenario(robot, duration=duration)
    for law in LAWS:
        ref = run(sc, law)
        servo = ServoLoop.from_scenario(sc, law)
        t0 = time.perf_counter()
        res = run_servo(servo, MujocoPlant(robot, servo.command_kind), sc.camera, sc.duration,
                        sc.q0)
        wall = time.perf_counter() - t0
        n = min(len(ref.t), len(res.t))
        row = {"arm": name, "law": law, "status_pinocchio": ref.status, "status_mujoco": res.status,
               "rms_pinocchio_px": ref.summary()["rms_error_last_5s_px"],
               "rms_mujoco_px": res.summary()["rms_error_last_5s_px"],
               "max_difference_px": float(np.nanmax(np.abs(ref.x[:n] - res.x[:n]))),
               "wall_mujoco_s": wall}
        report["plants"].append(row)
        print(f"  {law:18s} RMS last 5 s: pinocchio {row['rms_pinocchio_px']:.3f} px "
              f"({ref.status[:7]}), mujoco {row['rms_mujoco_px']:.3f} px ({res.status[:7]}); "
              f"max |x_mj - x_pin| {row['max_difference_px']:.1e} px; mujoco run {wall:.2f} s")

robot = load_robot("panda", features=[[0.0, 0.0, 0.1]])
sc = arm_scenario(robot, duration=duration)
for law in LAWS:
    res = run_scenario(sc, law, vision="aruco", camera_hz=30.0, latency_frames=1)
    acc = res.metadata["vision"]
    row = {"law": law, "status": res.status, "rms_px": res.summary()["rms_error_last_5s_px"],
           "max_px": res.summary()["max_error_px"], **acc}
    report["vision"].append(row)
    c, k = acc["corner_error_px"], acc["centre_error_px"]
    print(f"vision {law:18s} RMS last 5 s {row['rms_px']:.3f} px, max {row['max_px']:.2f} px "
          f"({res.status[:7]}); corners {c['mean']:.3f}/{c['p95']:.3f}/{c['max']:.3f} px, centre "
          f"{k['mean']:.3f}/{k['p95']:.3f}/{k['max']:.3f} px (mean/p95/max), {acc['lost']} lost, "
          f"render {acc['render_ms']['median']:.2f} ms, detect {acc['detect_ms']['median']:.2f} ms; marker "
          f"{acc['marker_side_px_first_frame']:.1f} px wide at the start")
for law in ("inverse-jacobian", "kinematic"):
    o = servo_overhead(sc, law)
    report["overhead"].append(o)
    print(f"servo update {law}: {o['update_us']:.1f} us, bare loop {o['step_us']:.1f} us, "
          f"overhead {o['overhead_us']:.1f} us")
if args.json:
    with open(args.json, "w") as fh:
        json.dump(report, fh, indent=2)
