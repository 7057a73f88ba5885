"""Third-party URDFs (pybullet's ``pybullet_data``, the Robotics Toolbox's ``rtb-data``): every
law, 20 s, default scenario.

    python scripts/third_party.py [--duration S] [--only NAME]

Prints one row per URDF and law: RMS image error over the last 5 s [px] and the summary
status, or the typed error. Also runs two inertia-free variants of the KUKA iiwa (no
<inertial>; point masses without rotational inertia) derived in a temporary folder. rtb-data's
URDFs run with the default end-effector frame (the last frame of the deepest joint).
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import tempfile
import time
import warnings

CASES = [  # (file under pybullet_data, end-effector frame)
    ("kuka_iiwa/model.urdf", "lbr_iiwa_link_7"),
    ("kuka_iiwa/model_vr_limits.urdf", "lbr_iiwa_link_7"),
    ("franka_panda/panda.urdf", "panda_hand"),
    ("xarm/xarm6_robot.urdf", "link6"),
    ("xarm/xarm6_robot_white.urdf", "link6"),
    ("xarm/xarm6_with_gripper.urdf", "link6"),
    ("pendulum5.urdf", "link4"),
    ("TwoJointRobot_w_fixedJoints.urdf", "link_23_cyl"),
]
#: rtb-data's expanded URDFs (under rtbdata/xacro; the .xacro files there are refused as xacro)
RTB_CASES = [
    "abb_irb140_description/urdf/irb140.urdf",
    "kuka_description/kuka_kr120/urdf/kr120r2500pro.urdf",
    "kuka_description/kuka_kr16/urdf/kr16_2.urdf",
    "kuka_description/kuka_kr210/urdf/kr210l150.urdf",
    "kuka_description/kuka_lbr_iiwa/urdf/lbr_iiwa_14_r820.urdf",
    "lynxmotion_al5d_description/urdf/al5d_robot.urdf",
    "unimation_puma560_description/urdf/puma560_robot.urdf",
]
LAWS = ("inverse-jacobian", "transpose-jacobian", "kinematic")


def inertia_free_variants(data_dir: str, folder: str) -> list[tuple[str, str]]:
    """KUKA iiwa copies: no <inertial> at all, and point masses (zero rotational inertia)."""
    src = os.path.join(data_dir, "kuka_iiwa", "model.urdf")
    text = open(src, encoding="utf-8").read()
    massless = re.sub(r"<inertial>.*?</inertial>", "", text, flags=re.S)
    point = re.sub(r'i(xx|yy|zz|xy|xz|yz)="[^"]*"', r'i\1="0"', text)
    out = []
    for name, body in (("iiwa_massless.urdf", massless), ("iiwa_point_masses.urdf", point)):
        path = os.path.join(folder, name)
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(body)
        out.append((path, "lbr_iiwa_link_7"))
    return out


def cases() -> list[tuple[str, str, str | None]]:
    """``(label, URDF path, end-effector frame or None)`` of every case; the inertia-free
    variants are written into a fresh temporary folder."""
    import pybullet_data

    data_dir = pybullet_data.getDataPath()
    out = [(f, os.path.join(data_dir, f), ee) for f, ee in CASES]
    out += [(os.path.basename(p), p, ee) for p, ee in inertia_free_variants(data_dir, tempfile.mkdtemp())]
    try:
        import rtbdata
    except ImportError:
        return out
    rtb = os.path.join(os.path.dirname(rtbdata.__file__), "xacro")
    return out + [("rtb:" + os.path.basename(f), os.path.join(rtb, f), None) for f in RTB_CASES]


def measure(duration: float = 20.0, only: str | None = None):
    """One dict per case and law (``label``, ``law``; ``n``, ``summary`` and ``wall_s`` of a run,
    or ``error``: the typed error's class and message; ``law`` is None when the URDF did not
    load), as each run ends."""
    from visadapt.errors import VisadaptError
    from visadapt.experiments.scenarios.base import run
    from visadapt.experiments.scenarios.generic import arm_scenario
    from visadapt.model.robot import load_robot

    for label, path, ee in cases():
        if only and only not in label:
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                robot = load_robot(path, ee_frame=ee, features=[[0.0, 0.0, 0.1]])
            sc = arm_scenario(robot, duration=duration)
        except VisadaptError as exc:
            yield {"label": label, "law": None, "error": (type(exc).__name__, str(exc))}
            continue
        for law in LAWS:
            t0 = time.perf_counter()
            try:
                res = run(sc, law)
            except VisadaptError as exc:
                yield {"label": label, "law": law, "n": robot.nv, "error": (type(exc).__name__, str(exc))}
                continue
            yield {"label": label, "law": law, "n": robot.nv, "summary": res.summary(),
                   "wall_s": time.perf_counter() - t0}


def line(r: dict) -> str:
    """The printed line of one :func:`measure` row."""
    if r["law"] is None:
        return f"{r['label']:36s} {'(load)':20s} error: {r['error'][1]}"
    head = f"{r['label']:36s} {r['law']:20s} n={r['n']}"
    if "error" in r:
        return f"{head} {r['error'][0]}: {r['error'][1]}"
    s = r["summary"]
    rms = s["rms_error_last_5s_px"]
    return (f"{head} rms5={rms if rms is None else round(rms, 3)} px status={s['status']} "
            f"damped={s['damped_steps']} sat={s['torque_saturation_events']} "
            f"jl={s['joint_limit_violations']} wall={r['wall_s']:.1f}s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--only", default=None)
    args = ap.parse_args(argv)
    for r in measure(args.duration, args.only):
        print(line(r), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
