"""Measure the fault-tolerance table of docs/reliability.md (paper case, three controllers).

    python scripts/reliability.py [--duration 30] [--seeds 3] [--out out/reliability.md]

Every run is the paper case in paper mode (published laws, gains and initial estimates) with
one camera imperfection. Reported per controller: how many seeded runs stayed up (status
"ok"), the worst RMS image error over the last 10 s and the worst max error after t = 10 s
over the runs that stayed up. Noise-free conditions are deterministic (one run).

Timing: 5 ms controller / 1 ms RK4 (the paper's), except the 60 Hz camera rows: the camera
frame period must be an integer multiple of the control period (1/60 s is 3.33 x 5 ms), so
those rows use a 1/240 s controller (4 control periods per frame) and a 1/960 s RK4 step.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from visadapt.experiments.scenarios.base import run
from visadapt.experiments.scenarios.paper import paper_scenario
from visadapt.laws import Robustness
from visadapt.sim import SensorModel

LAWS = ("inverse-jacobian", "transpose-jacobian", "kinematic")
PAPER_TIMING = {"control_period": 0.005, "integrator_step": 0.001}
CAMERA_60HZ_TIMING = {"control_period": 1 / 240, "integrator_step": 1 / 960}

#: (label, sensor keyword arguments (seed added when noisy), timing, robust-mode options)
CONDITIONS = [
    ("ideal camera", {}, PAPER_TIMING, None),
    ("noise 0.5 px", {"noise_px": 0.5}, PAPER_TIMING, None),
    ("noise 1 px", {"noise_px": 1.0}, PAPER_TIMING, None),
    ("quantised to integer px", {"quantize": True}, PAPER_TIMING, None),
    ("difference velocity (200 Hz)", {"velocity": "difference"}, PAPER_TIMING, None),
    ("60 Hz camera, latency 0", {"frame_period": 1 / 60}, CAMERA_60HZ_TIMING, None),
    ("60 Hz camera, latency 1 frame", {"frame_period": 1 / 60, "latency_frames": 1},
     CAMERA_60HZ_TIMING, None),
    ("60 Hz camera, latency 3 frames", {"frame_period": 1 / 60, "latency_frames": 3},
     CAMERA_60HZ_TIMING, None),
    ("60 Hz, difference velocity", {"frame_period": 1 / 60, "velocity": "difference"},
     CAMERA_60HZ_TIMING, None),
    ("noise 0.5 px + difference velocity", {"noise_px": 0.5, "velocity": "difference"},
     PAPER_TIMING, None),
    ("0.5 px + 60 Hz + 1 frame + difference", {"noise_px": 0.5, "frame_period": 1 / 60,
                                               "latency_frames": 1, "velocity": "difference"},
     CAMERA_60HZ_TIMING, None),
    ("noise 1 px, dead zone 2 px", {"noise_px": 1.0}, PAPER_TIMING,
     {"ramp_tau": 0.0, "dead_zone": 2.0}),
    ("0.5 px + 60 Hz + 1 frame + difference (0.1 s filter), dead zone",
     {"noise_px": 0.5, "frame_period": 1 / 60, "latency_frames": 1, "velocity": "difference",
      "velocity_filter": 0.1}, CAMERA_60HZ_TIMING,
     {"ramp_tau": 0.0, "dead_zone": 2.0}),
]


def measure(duration: float, seeds: int):
    """Rows ``(label, {law: (n_ok, n_runs, rms_last_10s, max_after_10s, first_abort)})``."""
    base = paper_scenario(duration=duration)
    rows = []
    for label, sensor_kw, timing, robust in CONDITIONS:
        sc = base if robust is None else base.with_(mode="robust", robust=Robustness(**robust))
        noisy = sensor_kw.get("noise_px", 0.0) > 0
        cells = {}
        for law in LAWS:
            n_ok, rms, mx, aborts = 0, [], [], []
            for seed in range(seeds if noisy else 1):
                sensors = SensorModel(seed=seed, **sensor_kw) if sensor_kw else None
                res = run(sc, law, sensors=sensors, **timing)
                en, t = res.error_norm, res.t
                if res.ok:
                    n_ok += 1
                    last = en[t >= t[-1] - 10.0 - 1e-9]
                    rms.append(float(np.sqrt(np.mean(last**2))))
                    mx.append(float(en[t >= 10.0 - 1e-9].max()))
                else:
                    aborts.append(float(t[-1]))
            cells[law] = (n_ok, seeds if noisy else 1, max(rms) if rms else None,
                          max(mx) if mx else None, min(aborts) if aborts else None)
        rows.append((label, cells))
    return rows


def markdown(rows) -> str:
    head = "| camera | " + " | ".join(LAWS) + " |"
    lines = [head, "|" + " --- |" * (len(LAWS) + 1)]
    for label, cells in rows:
        out = []
        for law in LAWS:
            n_ok, n, rms, mx, abort = cells[law]
            if rms is None:
                out.append(f"aborted ({n - n_ok}/{n}), first at {abort:.1f} s")
            else:
                s = f"{rms:.2f} / {mx:.2f}"
                if n > 1 or n_ok < n:
                    s += f" ({n_ok}/{n} ok" + (f", abort at {abort:.1f} s)" if abort else ")")
                out.append(s)
        lines.append(f"| {label} | " + " | ".join(out) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--out", default=os.path.join("out", "reliability.md"))
    args = parser.parse_args()
    t0 = time.perf_counter()
    table = markdown(measure(args.duration, args.seeds))
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as fh:
        fh.write(table + "\n")
    print(table)
    print(f"({time.perf_counter() - t0:.0f} s wall; cells: RMS over the last 10 s / max after "
          f"10 s [px], worst over the seeds that stayed up)")


if __name__ == "__main__":
    main()

