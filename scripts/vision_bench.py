"""Render and detection time per 640x480 frame, and the detector's corner error against the
true projection: the Panda and the UR5 scenes (MuJoCo, ``--render robot``) and the tag warp
(``--render tag``), ArUco 4x4_50 and AprilTag 36h11, over random poses near the start.

    python scripts/vision_bench.py [frames]      (default 60 frames per case)
"""

from __future__ import annotations

import sys
import time

import numpy as np

from visadapt import load_robot
from visadapt.experiments.scenarios.generic import arm_scenario
from visadapt.vision import MarkerDetector, VisionSettings, render
from visadapt.vision.render import SceneRenderer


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


def main() -> None:
    frames = int(sys.argv[1]) if len(sys.argv) > 1 else 60
    print("| case | render ms | detect ms | lost | corner error mean / p95 / max px |")
    print("|---|---|---|---|---|")
    for name, detector, kind in (("panda", "aruco", "robot"), ("panda", "apriltag", "robot"),
                                 ("ur5", "apriltag", "robot"), ("panda", "aruco", "tag"),
                                 ("panda", "apriltag", "tag")):
        r = bench(name, detector, kind, frames)
        print(f"| {r['case']} | {r['render_ms']:.1f} | {r['detect_ms']:.1f} | {r['lost']} | "
              f"{r['corner_mean_px']:.3f} / {r['corner_p95_px']:.3f} / {r['corner_max_px']:.3f} |",
              flush=True)


if __name__ == "__main__":
    main()
