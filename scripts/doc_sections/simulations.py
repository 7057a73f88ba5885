"""Tables of ``visadapt paper``, ``visadapt run`` and ``visadapt compare`` (in this process):
the summaries of the runs each command saves."""

from __future__ import annotations

import json
import os
import tempfile

from .common import LAW_HEADER, LAWS, cli, cli_file, header, px, table


def runs(argv) -> dict:
    """``visadapt ARGV`` (with ``--controller all`` unless ARGV names one) into a scratch
    folder: {law: SimulationResult} of the laws it ran."""
    from visadapt.sim import load

    with tempfile.TemporaryDirectory() as tmp:
        law = [] if "--controller" in argv else ["--controller", "all"]
        cli([*argv, *law, "--no-plots", "--quiet", "--out", tmp])
        return {law: load(os.path.join(tmp, law)) for law in LAWS if os.path.isdir(os.path.join(tmp, law))}


def summaries(argv) -> dict:
    """``visadapt ARGV`` as :func:`runs`: {law: the summary.json it wrote}."""
    with tempfile.TemporaryDirectory() as tmp:
        law = [] if "--controller" in argv else ["--controller", "all"]
        cli([*argv, *law, "--no-plots", "--quiet", "--out", tmp])
        found = {}
        for name in LAWS:
            path = os.path.join(tmp, name, "summary.json")
            if os.path.isfile(path):
                with open(path, encoding="utf-8") as fh:
                    found[name] = json.load(fh)
        return found


def rms_cells(results: dict) -> list[str]:
    """RMS over the last 5 s per law, ``0.123 px``."""
    return [px(results[law].summary()["rms_error_last_5s_px"]) for law in LAWS]


@header("law", "final error", "RMS last 5 s", "max error", "max abs torque", "min σ(Ĵ*)")
def paper() -> str:
    """`visadapt paper` (paper mode, 30 s): the three laws' summaries."""
    results = runs(["paper"])
    names = {"inverse-jacobian": "inverse-Jacobian-like (eqs. 22-31)",
             "transpose-jacobian": "transpose-Jacobian (eqs. 35-38)", "kinematic": "kinematic (eq. 39)"}
    rows = []
    for law in LAWS:
        s = results[law].summary()
        torque = s["max_abs_torque"]
        rows.append([names[law], px(s["final_error_px"]), px(s["rms_error_last_5s_px"]),
                     px(s["max_error_px"], 2),
                     "(velocity command)" if torque is None else f"{max(torque):.1f} N m",
                     f"{s['min_sigma_Jstar_hat']:.0f}"])
    return table(paper.header, rows)


ARMS = [("paper_3dof (generic unknowns)", ["--robot", "paper_3dof"]),
        ("panda (fingers locked)", ["--robot", "panda"]),
        ("panda, 3 points (15 cm apart, `--features 3`; the pose target, 24 px initial error)",
         ["--robot", "panda", "--features", "3"]),
        ("ur3", ["--robot", "ur3"]), ("ur5", ["--robot", "ur5"]), ("ur10", ["--robot", "ur10"]),
        ("kinova (continuous joints, nq = 9, nv = 6)", ["--robot", "kinova"]),
        ("z1 (gripper locked)", ["--robot", "z1"]), ("xarm7", ["--robot", "xarm7"])]


def _percent_range(values) -> str:
    lo, hi = (round(100 * v) for v in (min(values), max(values)))
    return f"{lo} %" if lo == hi else f"{lo}-{hi} %"


@header("arm", "n", "m1 / m2 / p", *LAW_HEADER, "peak torque / limit")
def arms() -> str:
    """`visadapt run --robot R [--features 3] --controller all` (robust mode, 20 s) per arm."""
    rows = []
    for label, argv in ARMS:
        res = runs(["run", *argv])
        first = res[LAWS[0]]
        sizes = f"{first.a_z_hat.shape[1]} / {first.a_zperp_hat.shape[1]} / {first.a_d_hat.shape[1]}"
        peaks = [res[law].summary()["peak_command_over_limit"] for law in LAWS[:2]]
        rows.append([label, first.dq.shape[1], sizes, *rms_cells(res),
                     _percent_range([p for p in peaks if p is not None]) if any(peaks) else "-"])
    return table(arms.header, rows)


@header("points", *LAW_HEADER)
def panda_features() -> str:
    """`visadapt run --robot panda --features N` (robust mode, 20 s), N = 4, 6, 8."""
    rows = [[n, *rms_cells(runs(["run", "--robot", "panda", "--features", str(n)]))] for n in (4, 6, 8)]
    return table(panda_features.header, rows)


LONG_RUN = ["--duration", "120", "--noise-px", "1", "--camera-hz", "30", "--latency-frames", "2",
            "--dropout", "0.05", "--velocity", "difference"]
LONG_ARMS = [("paper arm", ["--robot", "paper_3dof"]), ("Panda", ["--robot", "panda"]),
             ("UR5", ["--robot", "ur5"]), ("xArm7", ["--robot", "xarm7"]),
             ("Kinova", ["--robot", "kinova"]), ("Z1", ["--robot", "z1"]),
             ("Panda, 3 points", ["--robot", "panda", "--features", "3"])]


@header("arm", *LAW_HEADER, "status")
def long_run() -> str:
    """120 s at 30 Hz, 2 frames late, 1 px noise, 5 % dropouts, per arm (``LONG_RUN``)."""
    rows = []
    for label, argv in LONG_ARMS:
        res = runs(["run", *argv, *LONG_RUN])
        cells = []
        for law in LAWS:
            s = res[law].summary()
            n = res[law].z.shape[1]
            per_point = f" ({s['rms_error_last_5s_px'] / n ** 0.5:.2f})" if n > 1 else ""
            cells.append(px(s["rms_error_last_5s_px"]) + per_point)
        statuses = sorted({res[law].status.split(":")[0] for law in LAWS})
        rows.append([label, *cells, " / ".join(statuses)])
    return table(long_run.header, rows)


MARKER_4 = "0.06,0.06,0.1;-0.06,0.06,0.1;-0.06,-0.06,0.1;0.06,-0.06,0.1"
MARKER_METHODS = ("kinematic,kinematic-ls,inverse-jacobian-ls,transpose-jacobian-ls,kinematic-calibrated,"
                  "ibvs,ibvs-true-depth,depth-dividing,depth-dividing-projected,broyden")
COMPARE = {
    "compare-paper": ["--paper", "--samples", "10", "--max-initial-error", "40", "--workers", "2"],
    "compare-paper-negative": ["--paper", "--d-c-hat", "-4", "--samples", "10", "--max-initial-error",
                               "40", "--workers", "2"],
    "compare-panda": ["--robot", "panda", "--samples", "6", "--max-initial-error", "60", "--workers", "2"],
    "compare-ur5": ["--robot", "ur5"],
    "compare-noise": ["--paper", "--noise-px", "0.5", "--camera-hz", "50", "--latency-frames", "1",
                      "--velocity", "difference"],
    "compare-marker-panda": ["--robot", "panda", "--features", MARKER_4, "--trajectory", "pose",
                             "--methods", MARKER_METHODS],
    "compare-marker-ur5": ["--robot", "ur5", "--features", MARKER_4, "--trajectory", "pose",
                           "--methods", MARKER_METHODS],
    "compare-marker-ur5-paper-laws": ["--robot", "ur5", "--features", MARKER_4, "--trajectory", "pose",
                                      "--methods", "inverse-jacobian,transpose-jacobian"],
}


def compare(section: str) -> str:
    """`visadapt compare ARGS` (``COMPARE[section]``): the table.md it writes."""
    return cli_file(["compare", *COMPARE[section]], "table.md", ok=(0,)).strip() + "\n"
