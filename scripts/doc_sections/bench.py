"""Tables of ``visadapt bench --json FILE`` (one run shared by the step and servo loop tables
of docs/performance.md)."""

from __future__ import annotations

import functools

from .common import LAW_HEADER, LAWS, bold, cli_file, header, json_of, table

STEP_ROBOTS = {"paper_3dof": "paper arm (3 DOF)", "ur5": "UR5", "panda": "Panda, 1 point",
               "panda_3pt": "Panda, 3 points", "chain12": "12-DOF chain"}
#: the row whose step-time targets docs/performance.md states (in bold)
TARGET_ROBOT = "panda"


@functools.cache
def bench_json() -> dict:
    """The JSON of one full ``visadapt bench`` in this process."""
    return json_of(cli_file(["bench", "--quiet"], "bench.json", flag="--json", ok=(0,)))


def _us(value: float) -> str:
    return f"{value:.1f} µs" if value < 100 else f"{value:.0f} µs"


@header("robot", *LAW_HEADER, "Pinocchio (torque laws / kinematic)",
                  "numpy backend, inverse-Jacobian")
def bench_steps() -> str:
    """`visadapt bench`: the step table (median of `Controller.step`, ratio to the Pinocchio calls)."""
    steps = {(r["robot"], r["controller"]): r for r in bench_json()["steps"]}
    rows = []
    for robot, label in STEP_ROBOTS.items():
        by_law = {law: steps[(robot, law)] for law in LAWS}
        target = robot == TARGET_ROBOT
        cells = [bold(_us(by_law[law]["median_us"]), target) + f" ({by_law[law]['ratio']:.2f}x)"
                 for law in LAWS[:2]]
        cells.append(bold(_us(by_law["kinematic"]["median_us"]), target))
        cells.append(f"{by_law[LAWS[0]]['pinocchio_us']:.1f} / {by_law['kinematic']['pinocchio_us']:.1f} µs")
        numpy_us = by_law[LAWS[0]].get("numpy_median_us")
        cells.append("-" if numpy_us is None else _us(numpy_us))
        rows.append([label, *cells])
    return table(bench_steps.header, rows)


@header("law", "latency compensation + observer", "bare loop", "`update`", "overhead",
                  "overhead, a frame every tick")
def bench_servo() -> str:
    """`visadapt bench`: the servo loop update table (`"servo"` of its JSON)."""
    rows = []
    for r in bench_json()["servo"]:
        law = LAW_HEADER[LAWS.index(r["controller"])]
        on = r["compensation"]
        rows.append([law, "on (robust default)" if on else "off (`predict_image=False`)",
                     _us(r["step_us"]), _us(r["update_us"]), bold(_us(r["overhead_us"]), on),
                     _us(r["overhead_frame_us"])])
    return table(bench_servo.header, rows)
