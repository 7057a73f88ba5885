"""Tables of the measuring scripts, imported and run in this process:
``scripts/third_party.py``, ``scripts/reliability.py`` (the camera table and ``--long``),
``scripts/vision_bench.py`` (frames and ``--floor``) and the vision runs of docs/vision.md."""

from __future__ import annotations

import shlex

from .common import LAW_HEADER, LAWS, header, px, script, table
from .simulations import summaries

#: what a URDF's row says beyond its file name
URDF_NOTES = {"franka_panda/panda.urdf": "fingers locked: mimic / off the chain",
              "xarm/xarm6_with_gripper.urdf": "5 mimic joints + drive locked",
              "pendulum5.urdf": "planar, 5 continuous joints",
              "iiwa_massless.urdf": "the KUKA iiwa without `<inertial>`",
              "iiwa_point_masses.urdf": "the KUKA iiwa with point masses"}


def _urdf_cell(r: dict) -> str:
    if "error" in r:
        return f"`{r['error'][0]}`"
    s = r["summary"]
    return px(s["rms_error_last_5s_px"]) + ("" if s["status"] == "ok" else f" ({s['status']})")


@header("URDF", "n", *LAW_HEADER)
def third_party() -> str:
    """`python scripts/third_party.py`: every law on each third-party URDF, 20 s."""
    by = {}
    for r in script("scripts/third_party.py").measure():
        by.setdefault(r["label"], []).append(r)
    rows = []
    for label, found in by.items():
        note = URDF_NOTES.get(label)
        name = label.replace("rtb:", "rtb: ") + (f" ({note})" if note else "")
        if found[0]["law"] is None:
            rows.append([name, "-", *([f"`{found[0]['error'][0]}` (load)"] * len(LAWS))])
            continue
        cells = {r["law"]: _urdf_cell(r) for r in found}
        rows.append([name, found[0]["n"], *(cells[law] for law in LAWS)])
    return table(third_party.header, rows)


def _script_table(fn, made) -> str:
    head, rows = made
    if tuple(head) != fn.header:
        raise SystemExit(f"doc_tables: the script's header {head} is not the page's {fn.header}")
    return table(fn.header, rows)


@header("camera", *LAW_HEADER)
def reliability() -> str:
    """`python scripts/reliability.py`: the paper case under each camera imperfection."""
    rel = script("scripts/reliability.py")
    return _script_table(reliability, rel.camera_rows(rel.measure(30.0, 3)))


@header("law", "paper mode", "dead zone 2 px + 0.1 s velocity filter")
def reliability_long() -> str:
    """`python scripts/reliability.py --long`: 120 s, 3 seeds, paper mode and robust measures."""
    rel = script("scripts/reliability.py")
    return _script_table(reliability_long, rel.long_rows(rel.long_run(3)))


VISION_FRAMES = 60
DETECTORS = {"aruco": "ArUco 4x4_50", "apriltag": "AprilTag 36h11"}
ROBOTS = {"panda": "Panda", "ur5": "UR5"}


@header("case", "render ms", "detect ms", "lost", "corner error mean / p95 / max px")
def vision_frames() -> str:
    """`python scripts/vision_bench.py 60`: render and detection time, corner error."""
    bench = script("scripts/vision_bench.py")
    rows = []
    for name, detector, kind in bench.CASES:
        r = bench.bench(name, detector, kind, VISION_FRAMES)
        rows.append([f"{ROBOTS[name]}, {DETECTORS[detector]}, `--render {kind}`", f"{r['render_ms']:.1f}",
                     f"{r['detect_ms']:.1f}", r["lost"],
                     f"{r['corner_mean_px']:.3f} / {r['corner_p95_px']:.3f} / {r['corner_max_px']:.3f}"])
    return table(vision_frames.header, rows)


#: the closed-loop vision runs of docs/vision.md: (row label, `visadapt run` arguments with
#: the renderer, the same with the tag warp or None, the scenario's name in `--floor`)
VISION_RUNS = [
    ("Panda ArUco", "--robot panda --vision aruco --render robot --features marker --camera-hz 30 "
     "--latency-frames 1", "--robot panda --vision aruco --render tag --marker-standoff 0.12 "
     "--features marker --camera-hz 30 --latency-frames 1", "panda aruco"),
    ("UR5 AprilTag", "--robot ur5 --vision apriltag --render robot --features marker --camera-hz 30 "
     "--latency-frames 1 --controller kinematic", "--robot ur5 --vision apriltag --render tag "
     "--marker-standoff 0.12 --features marker --camera-hz 30 --latency-frames 1 --controller kinematic",
     "ur5 apriltag"),
    ("UR5 occlusion", "--scenario examples/ur5_occlusion.toml", None, "ur5_occlusion.toml"),
]


def _loop_rms(s: dict) -> str:
    return "(aborted)" if s["status"].startswith("aborted") else f"{s['rms_error_last_5s_px']:.3f}"


def _floor_cell(s: dict) -> str:
    status = s["status"].split(":")[0]
    return f"{s['rms_error_last_5s_px']:.3f}" + ("" if status == "ok" else f" ({status})")


@header("scenario", "law", "RMS last 5 s px, `--render robot`", "status", "lost / occluded",
                  "RMS, `--render tag`", "RMS, true image (`--floor`)", "wall s robot / tag")
def vision_loop() -> str:
    """The five `visadapt run` commands of docs/vision.md and `python scripts/vision_bench.py --floor`."""
    from .common import ROOT

    floor = {(r["scenario"], r["law"]): r["summary"] for r in script("scripts/vision_bench.py").floor_rows()}
    rows = []
    for label, robot_args, tag_args, floor_name in VISION_RUNS:
        robot_runs = summaries(["run", *shlex.split(robot_args.replace("examples/", ROOT + "/examples/"))])
        tag_runs = summaries(["run", *shlex.split(tag_args)]) if tag_args else {}
        for law, s in robot_runs.items():
            tag = tag_runs.get(law)
            wall = f"{s['wall_time_s']:.0f} / {tag['wall_time_s']:.0f}" if tag else "-"
            rows.append([label, law, _loop_rms(s), s["status"], f"{s['lost_frames']} / {s['occluded_frames']}",
                         _loop_rms(tag) if tag else "-", _floor_cell(floor[(floor_name, law)]), wall])
    return table(vision_loop.header, rows)


@header("arm", "law", "RMS per 60 s [px]", "move a_z", "a_z⊥", "a_d", "min σ_min(Ĵ\\*)", "status")
def long_setpoint() -> str:
    """`python scripts/long_setpoint.py --robot R --duration 600` (Panda, UR5 and xArm7)."""
    import sys
    from concurrent.futures import ProcessPoolExecutor

    ls = script("scripts/long_setpoint.py")
    sys.modules[ls.__name__] = ls  # the workers unpickle its function by the module's name
    runs = [(robot, duration, law) for robot, duration in ls.TABLE_RUNS for law in LAWS]
    with ProcessPoolExecutor(2) as pool:  # (forked: the script's module is this process's)
        rows = list(pool.map(ls.table_cells, runs))
    arms = {"panda": "Panda", "ur5": "UR5", "xarm7": "xArm7"}
    for r in rows:
        r[0], r[1] = arms.get(r[0], r[0]), LAW_HEADER[LAWS.index(r[1])]
    return table(long_setpoint.header, rows)
