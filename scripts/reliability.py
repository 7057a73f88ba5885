"""Measure the fault-tolerance table of docs/reliability.md (paper case, three controllers).

    python scripts/reliability.py [--duration 30] [--seeds 3] [--out out/reliability.md]
    python scripts/reliability.py --long [--seeds 3]     the 120 s runs (paper mode against
                                                         sigma-mod + dead zone + 0.1 s filter)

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
LAW_HEADER = ("inverse-Jacobian", "transpose-Jacobian", "kinematic")
PAPER_TIMING = {"control_period": 0.005, "integrator_step": 0.001}
CAMERA_60HZ_TIMING = {"control_period": 1 / 240, "integrator_step": 1 / 960}

#: (label, sensor keyword arguments (seed added when noisy), timing, robust-mode options)
CONDITIONS = [
    ("ideal", {}, PAPER_TIMING, None),
    ("noise 0.5 px", {"noise_px": 0.5}, PAPER_TIMING, None),
    ("noise 1 px", {"noise_px": 1.0}, PAPER_TIMING, None),
    ("quantised to integer px", {"quantize": True}, PAPER_TIMING, None),
    ("difference velocity (200 Hz, no noise)", {"velocity": "difference"}, PAPER_TIMING, None),
    ("60 Hz camera, latency 0", {"frame_period": 1 / 60}, CAMERA_60HZ_TIMING, None),
    ("60 Hz camera, latency 1 frame", {"frame_period": 1 / 60, "latency_frames": 1},
     CAMERA_60HZ_TIMING, None),
    ("60 Hz camera, latency 3 frames", {"frame_period": 1 / 60, "latency_frames": 3},
     CAMERA_60HZ_TIMING, None),
    ("60 Hz camera, difference velocity", {"frame_period": 1 / 60, "velocity": "difference"},
     CAMERA_60HZ_TIMING, None),
    ("noise 0.5 px + difference velocity", {"noise_px": 0.5, "velocity": "difference"},
     PAPER_TIMING, None),
    ("0.5 px + 60 Hz + 1 frame + difference", {"noise_px": 0.5, "frame_period": 1 / 60,
                                               "latency_frames": 1, "velocity": "difference"},
     CAMERA_60HZ_TIMING, None),
    ("noise 1 px, every other field at its default", {"noise_px": 1.0}, PAPER_TIMING, {"ramp_tau": 0.0}),
    ("noise 1 px, dead zone 2 px", {"noise_px": 1.0}, PAPER_TIMING,
     {"ramp_tau": 0.0, "dead_zone": 2.0}),
    ("0.5 px + 60 Hz + 1 frame + difference with a 0.1 s velocity filter, dead zone 2 px",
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


#: the sub-heading row above the first condition with robust measures
ROBUST_HEADING = '*robust measures (mode "robust", `Robustness(ramp_tau=0, ...)`)*'


def _cell(n_ok: int, n: int, rms, mx, abort) -> str:
    if rms is None:
        return f"aborts at {abort:.1f} s" if n == 1 else f"aborts ({n_ok}/{n}), earliest {abort:.1f} s"
    out = f"{rms:.2f} / {mx:.2f}"
    if n > 1 or n_ok < n:
        out += f" ({n_ok}/{n}" + (f", earliest abort {abort:.1f} s)" if abort else ")")
    return out


def markdown(header, rows) -> str:
    """A markdown table of ``header`` and ``rows``."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def camera_rows(rows) -> tuple[list, list]:
    """``(header, rows)`` of the camera table of docs/reliability.md (cells: RMS over the
    last 10 s / max after 10 s [px]) from :func:`measure`'s rows."""
    out, robust_seen = [], False
    for (label, cells), (_, _, _, robust) in zip(rows, CONDITIONS, strict=True):
        if robust is not None and not robust_seen:
            out.append([ROBUST_HEADING, *([""] * len(LAWS))])
            robust_seen = True
        out.append([label, *(_cell(*cells[law]) for law in LAWS)])
    return ["camera", *LAW_HEADER], out


LONG_SENSOR = {"noise_px": 0.5, "frame_period": 1 / 60, "latency_frames": 1, "velocity": "difference"}
#: (the paper's own gains: K = 40 I is not sized from M, which the transpose law's
#: Gram-normalised K1 assumes, so eq. 35's K1 stays)
LONG_ROBUST = {"ramp_tau": 0.0, "dead_zone": 2.0, "normalised_transpose": False}


def long_run(seeds: int = 3, duration: float = 120.0) -> dict:
    """The 120 s runs of the paper case under ``LONG_SENSOR`` (seeds ``0..seeds-1``), paper mode
    and robust mode with ``LONG_ROBUST`` and a 0.1 s velocity filter (no latency
    compensation): ``{(law, robust): [(ok, abort_time, max_after_10s, rms_last_30s)]}``."""
    from visadapt.runtime.options import LoopOptions

    base = paper_scenario(duration=duration)
    robust_sc = base.with_(mode="robust", robust=Robustness(**LONG_ROBUST),
                           loop=LoopOptions.robust(predict_image=False))
    out = {}
    for law in LAWS:
        for robust, sc in ((False, base), (True, robust_sc)):
            runs = []
            for seed in range(seeds):
                extra = {"velocity_filter": 0.1} if robust else {}
                res = run(sc, law, sensors=SensorModel(seed=seed, **LONG_SENSOR, **extra), **CAMERA_60HZ_TIMING)
                en, t = res.error_norm, res.t
                if not res.ok:  # (aborted: its time is the result)
                    runs.append((False, float(t[-1]), None, None))
                    continue
                runs.append((True, float(t[-1]), float(en[t >= 10.0 - 1e-9].max()),
                             float(np.sqrt(np.mean(en[t >= t[-1] - 30.0 - 1e-9] ** 2)))))
            out[(law, robust)] = runs
    return out


def _span(values, digits: int = 2) -> str:
    lo, hi = f"{min(values):.{digits}f}", f"{max(values):.{digits}f}"
    return lo if lo == hi else f"{lo}-{hi}"


def long_rows(result: dict) -> tuple[list, list]:
    """``(header, rows)`` of the long-run table of docs/reliability.md (ranges over the seeds)
    from :func:`long_run`'s result."""
    rows = []
    for law, name in zip(LAWS, LAW_HEADER, strict=True):
        cells = []
        for robust in (False, True):
            runs = result[(law, robust)]
            if not all(r[0] for r in runs):
                cells.append(f"aborts at {_span([r[1] for r in runs if not r[0]])} s"
                             + ("" if not any(r[0] for r in runs) else
                                f" ({sum(not r[0] for r in runs)}/{len(runs)})"))
            else:
                cells.append(f"max after 10 s {_span([r[2] for r in runs])} px, RMS last 30 s "
                             f"{_span([r[3] for r in runs])} px")
        rows.append([name, *cells])
    return ["law", "paper mode", "dead zone 2 px + 0.1 s velocity filter"], rows


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--long", action="store_true", help="the 120 s runs instead")
    parser.add_argument("--out", default=os.path.join("out", "reliability.md"))
    args = parser.parse_args()
    t0 = time.perf_counter()
    made = long_rows(long_run(args.seeds)) if args.long else camera_rows(measure(args.duration, args.seeds))
    table = markdown(*made)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as fh:
        fh.write(table + "\n")
    print(table)
    print(f"({time.perf_counter() - t0:.0f} s wall)")


if __name__ == "__main__":
    main()
