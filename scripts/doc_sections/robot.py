"""Tables of the robot-side commands: ``scripts/on_robot.py --json`` (MuJoCo twin, ArUco),
``examples/franky_sim_servo.py`` (a law on franky-sim) and
``python -m visadapt.experiments.bench.realtime [--libfranka-priorities]`` (the 1 kHz loop)."""

from __future__ import annotations

import functools
import os
import subprocess
import sys
import tempfile

from .common import LAW_HEADER, LAWS, ROOT, header, json_of, script, table


@functools.cache
def on_robot() -> dict:
    """The JSON of ``python scripts/on_robot.py`` (a subprocess: the script runs at import)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "on_robot.json")
        subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "on_robot.py"), "--json", path],
                       check=True, cwd=ROOT)
        with open(path, encoding="utf-8") as fh:
            return json_of(fh.read())


@header("arm", *LAW_HEADER)
def twin() -> str:
    """`python scripts/on_robot.py`: RMS last 5 s on visadapt's plant / on MuJoCo (servo loop)."""
    rows = {}
    for r in on_robot()["plants"]:
        cell = f"{r['rms_pinocchio_px']:.3f} / {r['rms_mujoco_px']:.3f} px ({r['max_difference_px']:.1e} apart)"
        rows.setdefault(r["arm"], {})[r["law"]] = cell
    return table(twin.header, [[arm, *(cells[law] for law in LAWS)] for arm, cells in rows.items()])


def _mean_p95_max(d: dict, unit: str = " px") -> str:
    return f"{d['mean']:.3f} / {d['p95']:.3f} / {d['max']:.3f}{unit}"


@header("law", "RMS last 5 s", "max error", "detector corners (mean / p95 / max)",
                  "marker centre (mean / p95 / max)")
def aruco() -> str:
    """`python scripts/on_robot.py`: the Panda through the rendered ArUco marker (30 Hz, 1 frame)."""
    rows = [[r["law"], f"{r['rms_px']:.3f} px", f"{r['max_px']:.2f} px", _mean_p95_max(r["corner_error_px"]),
             _mean_p95_max(r["centre_error_px"])] for r in on_robot()["vision"]]
    return table(aruco.header, rows)


FRANKY_SECONDS = 15.0


@header("law", "RMS over the last 5 s [px]", "largest command change",
                  "`update` median / p99 [µs]", "status")
def franky_sim() -> str:
    """`python examples/franky_sim_servo.py LAW 15` per law (franky-sim, FR3, in this process)."""
    from visadapt.drivers.franky import FRANKA_TORQUE_RATE

    servo = script("examples/franky_sim_servo.py")
    rows = []
    for law in LAWS:
        r = servo.main(law, FRANKY_SECONDS)
        rate = r["max_command_rate"]
        if law == "kinematic":
            change = f"{rate:.0f} rad/s²"
        else:
            change = f"{rate:.0f} N m/s" + (" (the rate limit)" if rate >= 0.999 * FRANKA_TORQUE_RATE else "")
        rows.append([law, f"{r['rms_last_5s_px']:.2f}", change,
                     f"{r['update_median_us']:.0f} / {r['update_p99_us']:.0f}", r["status"]])
    return table(franky_sim.header, rows)


@header("law", "threads", "median [µs]", "p99 [µs]", "max [µs]", "CPU median [µs]",
                  "ticks over 1.5 ms", "error, last second [px]")
def realtime() -> str:
    """`python -m visadapt.experiments.bench.realtime` and the same with `--libfranka-priorities`."""
    from visadapt.experiments.bench.realtime import franky_rows

    rows = []
    for normal, threads in ((True, "normal"), (False, "libfranka's")):
        for r in franky_rows(normal_priority=normal):
            if "skipped" in r:
                raise SystemExit(f"doc_tables: the 1 kHz table needs franky and franky-sim ({r['skipped']})")
            rows.append([r["controller"], threads, f"{r['median_us']:.0f}", f"{r['p99_us']:.0f}",
                         f"{r['max_us']:.0f}", f"{r['cpu_median_us']:.0f}", r["late_ticks"],
                         f"{r['error_last_s_px']:.2f}"])
    return table(realtime.header, rows)
