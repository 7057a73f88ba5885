"""The Franka Panda (fingers locked) servoed by a fixed, uncalibrated camera.

Three feature points on the hand, a 640x480 camera 1.7 m away, estimates wrong by 20 % on
the intrinsics, 5 cm / 5 deg on the camera pose, 10 % on every link translation, dynamics at
half the truth; robust mode, gains scaled to the arm. Optionally records a Meshcat animation.

    python scripts/panda.py [--points 1|3] [--duration 20] [--html out/panda.html]
"""

import argparse
import os

from visadapt import load_robot
from visadapt.experiments.scenarios.base import run, true_values
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.viz.plots import controller_figures

parser = argparse.ArgumentParser()
parser.add_argument("--points", type=int, choices=(1, 3), default=3)
parser.add_argument("--duration", type=float, default=20.0)
parser.add_argument("--out", default=os.path.join("out", "panda_script"))
parser.add_argument("--html", default=None)
args = parser.parse_args()

features = [[0.0, 0.0, 0.1], [0.15, 0.0, 0.05], [0.0, 0.15, 0.0]][: args.points]  # hand frame [m]
robot = load_robot("panda", features=features)  # fingers locked by default
scenario = arm_scenario(robot, duration=args.duration, start_offset_px=40.0)
print(f"unknowns: m1 = {scenario.image.m1}, m2 = {scenario.image.m2}, p = {scenario.dynamics.p}")

for law in ("inverse-jacobian", "transpose-jacobian", "kinematic"):
    result = run(scenario, law)
    folder = os.path.join(args.out, law)
    result.save(folder)
    controller_figures(result, folder, true_values(scenario), title=f"panda {law}:")
    s = result.summary()
    print(f"{law:>20}: {s['status']}, RMS last 5 s {s['rms_error_last_5s_px']:.3f} px, "
          f"peak |tau| {s['max_abs_torque']}, saturated steps {s['torque_saturation_events']}")
    if args.html and law == "inverse-jacobian":
        from visadapt.viz.viewer import record_html

        record_html(robot, scenario.camera, result.t, result.q, result.x, result.x_d, args.html,
                    camera_estimated=scenario.camera_estimated)
