"""Render and detection time per 640x480 frame, and the detector's corner error against the
true projection: the Panda and the UR5 scenes (MuJoCo, ``--render robot``) and the tag warp
(``--render tag``), ArUco 4x4_50 and AprilTag 36h11, over random poses near the start.

    python scripts/vision_bench.py [frames]      (default 60 frames per case)
    python scripts/vision_bench.py --floor       the loop's floor without vision

``--floor``: the same marker-corner scenarios (Panda ArUco, UR5 AprilTag, the UR5 occlusion
file) through the servo loop fed the TRUE image at 30 Hz, one frame late (no rendering, no
detector, no occlusion): what the camera's timing alone leaves of the RMS error.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from visadapt import load_robot
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.vision import MarkerDetector, VisionSettings, render
from visadapt.vision.scene import SceneRenderer

#: (robot, detector, render) of the frame table
CASES = (("panda", "aruco", "robot"), ("panda", "apriltag", "robot"), ("ur5", "apriltag", "robot"),
         ("panda", "aruco", "tag"), ("panda", "apriltag", "tag"))


def bench(name: str, detector: str, kind: str, frames: int) -> dict:
    robot = load_robot(name, features=[[0.0, 0.0, 0.1]])
    sc = arm_scenario(robot, duration=5.0)
    settings = VisionSettings(detector=detector, render=kind, features="marker",
                              standoff=0.12)
    marker = settings.marker_for(robot, sc.camera, sc.q0)
    corners = robot.with_features(marker.corners())
    scene = SceneRenderer(robot, sc.camera, marker) if kind == "robot" else None
    det = MarkerDetector(settings.dictionary)
    rng = np.random.default_rng(0)
    t_render, t_detect, errors, lost = [], [], [], 0
    for _ in range(frames):
        q = robot.configuration(robot.angles(sc.q0) + 0.08 * rng.standard_normal(robot.nv))
        truth = sc.camera.project(corners.feature_positions(q))
        t0 = time.perf_counter()
        frame = scene.render(q) if scene else render(marker, truth, 640, 480)
        t1 = time.perf_counter()
        found = det.find(frame, marker.marker_id)
        t2 = time.perf_counter()
        t_render.append(1e3 * (t1 - t0))
        t_detect.append(1e3 * (t2 - t1))
        if found is None:
            lost += 1
        else:
            errors.append(np.linalg.norm(found - truth, axis=1))
    if scene:
        scene.close()
    e = np.concatenate(errors) if errors else np.full(1, np.nan)
    return {"case": f"{name} {detector} {kind}", "render_ms": float(np.median(t_render)),
            "detect_ms": float(np.median(t_detect)), "lost": lost,
            "corner_mean_px": float(e.mean()), "corner_p95_px": float(np.percentile(e, 95)),
            "corner_max_px": float(e.max())}


def floor_rows():
    """The true-image runs of ``--floor``: one dict (``scenario``, ``law``, ``summary``) per
    scenario and law, as each run ends."""
    from visadapt.experiments.scenarios.base import record_scenario
    from visadapt.experiments.scenarios.config import load_scenario_file
    from visadapt.experiments.servo_runs import make_any_plant, marker_scenario
    from visadapt.laws import CONTROLLERS
    from visadapt.runtime.frames import CameraFrames
    from visadapt.servo.loop import ServoLoop
    from visadapt.servo.run import run_servo

    root = __file__.rsplit("/scripts/", 1)[0]
    cases = []
    for name, detector in (("panda", "aruco"), ("ur5", "apriltag")):
        robot = load_robot(name, features=[[0.0, 0.0, 0.1]])
        settings = VisionSettings(detector=detector, render="robot", features="marker")
        cases.append((f"{name} {detector}", marker_scenario(arm_scenario(robot), settings)[0]))
    cases.append(("ur5_occlusion.toml", load_scenario_file(f"{root}/examples/ur5_occlusion.toml")[0]))
    for label, sc in cases:
        for kind in CONTROLLERS:
            plant = make_any_plant("pinocchio", sc.robot, CONTROLLERS[kind].command_kind,
                                   sc.torque_limits, sc.integrator_step)
            servo = ServoLoop.from_scenario(sc, kind, between_frames="predict",
                                            velocity_filter=0.15)
            res = run_servo(servo, plant, sc.camera, sc.duration, sc.q0, sc.dq0,
                            sensor=CameraFrames(30.0, 1))
            record_scenario(res, sc)
            yield {"scenario": label, "law": kind, "summary": res.summary()}


def floor() -> None:
    print("| scenario | law | RMS last 5 s px | status |")
    print("|---|---|---|---|")
    for r in floor_rows():
        s = r["summary"]
        print(f"| {r['scenario']} | {r['law']} | {s['rms_error_last_5s_px']:.3f} | {s['status']} |",
              flush=True)


def main() -> None:
    if sys.argv[1:] == ["--floor"]:
        floor()
        return
    frames = int(sys.argv[1]) if len(sys.argv) > 1 else 60
    print("| case | render ms | detect ms | lost | corner error mean / p95 / max px |")
    print("|---|---|---|---|---|")
    for name, detector, kind in CASES:
        r = bench(name, detector, kind, frames)
        print(f"| {r['case']} | {r['render_ms']:.1f} | {r['detect_ms']:.1f} | {r['lost']} | "
              f"{r['corner_mean_px']:.3f} / {r['corner_p95_px']:.3f} / {r['corner_max_px']:.3f} |",
              flush=True)


if __name__ == "__main__":
    main()
