"""Write the documentation's tables of measured numbers, so that none is copied by hand.

    python scripts/doc_tables.py --list                 # the sections and the page of each
    python scripts/doc_tables.py SECTION [...]          # print the tables
    python scripts/doc_tables.py SECTION [...] --write  # and replace them in their pages

A table in ``docs/`` sits between ``<!-- table: scripts/doc_tables.py SECTION ... -->`` and
``<!-- /table -->``. Each section measures what its table shows with visadapt's own commands
(``visadapt paper``, ``run``, ``compare`` in-process, ``scripts/on_robot.py``) and formats
it. ``paper`` is deterministic and cheap (about 5 s): tests/test_site_tables.py compares the
committed table with a fresh one. The others take minutes to hours; their marker says on
which machine and when they were made, and the test checks their format.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LAWS = ("inverse-jacobian", "transpose-jacobian", "kinematic")
MARKER = re.compile(r"(<!-- table: scripts/doc_tables\.py ([\w-]+)[^\n]*-->\n)(.*?)(<!-- /table -->)",
                    re.S)


def _row(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _table(header, rows) -> str:
    return "\n".join([_row(header), "|" + "---|" * len(header), *(_row(r) for r in rows)]) + "\n"


def _cli(argv, ok=(0, 3, 4)) -> int:
    """``visadapt ARGV`` in this process; stops on a refused command (exit code not in ``ok``)."""
    from visadapt.cli.main import main

    code = main(argv)
    if code not in ok:
        raise SystemExit(f"doc_tables: 'visadapt {' '.join(argv)}' exited with {code}")
    return code


def _runs(argv) -> dict:
    """``visadapt ARGV --controller all`` into a scratch folder: {law: SimulationResult}."""
    from visadapt.sim import load

    with tempfile.TemporaryDirectory() as tmp:
        _cli([*argv, "--controller", "all", "--no-plots", "--quiet", "--out", tmp])
        return {law: load(os.path.join(tmp, law)) for law in LAWS}


# -- sections ------------------------------------------------------------------------------


def paper() -> str:
    """`visadapt paper` (paper mode, 30 s): the three laws' summaries."""
    results = _runs(["paper"])
    names = {"inverse-jacobian": "inverse-Jacobian-like (eqs. 22-31)",
             "transpose-jacobian": "transpose-Jacobian (eqs. 35-38)", "kinematic": "kinematic (eq. 39)"}
    rows = []
    for law in LAWS:
        s = results[law].summary()
        torque = s["max_abs_torque"]
        rows.append([names[law], f"{s['final_error_px']:.3f} px", f"{s['rms_error_last_5s_px']:.3f} px",
                     f"{s['max_error_px']:.2f} px",
                     "(velocity command)" if torque is None else f"{max(torque):.1f} N m",
                     f"{s['min_sigma_Jstar_hat']:.0f}"])
    return _table(["law", "final error", "RMS last 5 s", "max error", "max abs torque",
                   "min σ(Ĵ*)"], rows)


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


def arms() -> str:
    """`visadapt run --robot R [--features 3] --controller all` (robust mode, 20 s) per arm."""
    rows = []
    for label, argv in ARMS:
        res = _runs(["run", *argv])
        first = res[LAWS[0]]
        sizes = f"{first.a_z_hat.shape[1]} / {first.a_zperp_hat.shape[1]} / {first.a_d_hat.shape[1]}"
        peaks = [res[law].summary()["peak_command_over_limit"] for law in LAWS[:2]]
        rows.append([label, first.dq.shape[1], sizes,
                     *(f"{res[law].summary()['rms_error_last_5s_px']:.3f} px" for law in LAWS),
                     _percent_range([p for p in peaks if p is not None]) if any(peaks) else "-"])
    return _table(["arm", "n", "m1 / m2 / p", "inverse-Jacobian", "transpose-Jacobian",
                   "kinematic", "peak torque / limit"], rows)


def panda_features() -> str:
    """`visadapt run --robot panda --features N` (robust mode, 20 s), N = 4, 6, 8."""
    rows = []
    for n in (4, 6, 8):
        res = _runs(["run", "--robot", "panda", "--features", str(n)])
        rows.append([n, *(f"{res[law].summary()['rms_error_last_5s_px']:.3f} px" for law in LAWS)])
    return _table(["points", "inverse-Jacobian", "transpose-Jacobian", "kinematic"], rows)


LONG_RUN = ["--duration", "120", "--noise-px", "1", "--camera-hz", "30", "--latency-frames", "2",
            "--dropout", "0.05", "--velocity", "difference"]
LONG_ARMS = [("paper arm", ["--robot", "paper_3dof"]), ("Panda", ["--robot", "panda"]),
             ("UR5", ["--robot", "ur5"]), ("xArm7", ["--robot", "xarm7"]),
             ("Kinova", ["--robot", "kinova"]), ("Z1", ["--robot", "z1"]),
             ("Panda, 3 points", ["--robot", "panda", "--features", "3"])]


def long_run() -> str:
    """120 s at 30 Hz, 2 frames late, 1 px noise, 5 % dropouts, per arm (``LONG_RUN``)."""
    rows = []
    for label, argv in LONG_ARMS:
        res = _runs(["run", *argv, *LONG_RUN])
        cells = []
        for law in LAWS:
            s = res[law].summary()
            n = res[law].z.shape[1]
            per_point = f" ({s['rms_error_last_5s_px'] / n ** 0.5:.2f})" if n > 1 else ""
            cells.append(f"{s['rms_error_last_5s_px']:.3f} px{per_point}")
        statuses = sorted({res[law].status.split(":")[0] for law in LAWS})
        rows.append([label, *cells, " / ".join(statuses)])
    return _table(["arm", "inverse-Jacobian", "transpose-Jacobian", "kinematic", "status"], rows)


def _on_robot() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "on_robot.json")
        subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "on_robot.py"), "--json", path],
                       check=True, cwd=ROOT)
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)


def twin(report: dict | None = None) -> str:
    """`python scripts/on_robot.py`: RMS last 5 s on visadapt's plant / on MuJoCo (servo loop)."""
    report = report or _on_robot()
    rows = {}
    for r in report["plants"]:
        cell = f"{r['rms_pinocchio_px']:.3f} / {r['rms_mujoco_px']:.3f} px ({r['max_difference_px']:.1e} apart)"
        rows.setdefault(r["arm"], {})[r["law"]] = cell
    return _table(["arm", "inverse-Jacobian", "transpose-Jacobian", "kinematic"],
                  [[arm, *(cells[law] for law in LAWS)] for arm, cells in rows.items()])


def aruco(report: dict | None = None) -> str:
    """`python scripts/on_robot.py`: the Panda through the rendered ArUco marker (30 Hz, 1 frame)."""
    report = report or _on_robot()
    rows = []
    for r in report["vision"]:
        c, k = r["corner_error_px"], r["centre_error_px"]
        rows.append([r["law"], f"{r['rms_px']:.3f} px", f"{r['max_px']:.2f} px",
                     f"{c['mean']:.3f} / {c['p95']:.3f} / {c['max']:.3f} px",
                     f"{k['mean']:.3f} / {k['p95']:.3f} / {k['max']:.3f} px"])
    return _table(["law", "RMS last 5 s", "max error", "detector corners (mean / p95 / max)",
                   "marker centre (mean / p95 / max)"], rows)


MARKER_4 = "0.06,0.06,0.1;-0.06,0.06,0.1;-0.06,-0.06,0.1;0.06,-0.06,0.1"
MARKER_METHODS = ("kinematic,kinematic-ls,inverse-jacobian-ls,transpose-jacobian-ls,kinematic-calibrated,"
                  "ibvs,ibvs-true-depth,depth-dividing,depth-dividing-projected,broyden")
COMPARE = {
    "compare-paper": ["--paper", "--samples", "10", "--max-initial-error", "40", "--workers", "2"],
    "compare-paper-negative": ["--paper", "--d-c-hat", "-4", "--samples", "10", "--max-initial-error",
                               "40", "--workers", "2"],
    "compare-panda": ["--robot", "panda", "--samples", "6", "--max-initial-error", "60", "--workers", "2"],
    "compare-panda-negative": ["--robot", "panda", "--z-hat0", "-0.3", "--samples", "6",
                               "--max-initial-error", "60", "--workers", "2"],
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
    with tempfile.TemporaryDirectory() as tmp:
        _cli(["compare", *COMPARE[section], "--out", tmp], ok=(0,))
        with open(os.path.join(tmp, "table.md"), encoding="utf-8") as fh:
            return fh.read().strip() + "\n"


SECTIONS = {"paper": ("docs/paper.md", paper), "arms": ("docs/own-arm.md", arms),
            "panda-features": ("docs/comparison.md", panda_features),
            "long-run": ("docs/envelope.md", long_run), "twin": ("docs/servo.md", twin),
            "aruco": ("docs/servo.md", aruco),
            **{name: ("docs/comparison.md", lambda name=name: compare(name)) for name in COMPARE}}
CHEAP = ("paper",)


def committed(section: str) -> str:
    """The table of ``section`` as its page holds it now."""
    page, _ = SECTIONS[section]
    with open(os.path.join(ROOT, page), encoding="utf-8") as fh:
        found = [m.group(3) for m in MARKER.finditer(fh.read()) if m.group(2) == section]
    if len(found) != 1:
        raise SystemExit(f"{page}: {len(found)} tables of section {section!r} (expected 1)")
    return found[0]


def write(section: str, table: str) -> None:
    page, _ = SECTIONS[section]
    path = os.path.join(ROOT, page)
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    text = MARKER.sub(lambda m: m.group(1) + table + m.group(4) if m.group(2) == section else m.group(0),
                      text)
    with open(path + ".tmp", "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(path + ".tmp", path)


def main(argv=None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args == ["--list"]:
        for name, (page, fn) in SECTIONS.items():
            print(f"{name:32s} {page:22s} {(fn.__doc__ or 'visadapt compare').splitlines()[0]}")
        return 0
    update = "--write" in args
    names = [a for a in args if a != "--write"]
    unknown = [n for n in names if n not in SECTIONS]
    if unknown:
        print(f"doc_tables: unknown section {unknown[0]!r}; valid: {', '.join(SECTIONS)}", file=sys.stderr)
        return 2
    for name in names:
        table = SECTIONS[name][1]()
        print(f"{name}:\n{table}")
        if update:
            write(name, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
