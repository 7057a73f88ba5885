"""Write the documentation's tables of measured numbers, so that none is copied by hand.

    python scripts/doc_tables.py --list                 # the sections and the page of each
    python scripts/doc_tables.py SECTION [...]          # print the tables
    python scripts/doc_tables.py SECTION [...] --write  # and replace them in their pages

``--write`` also rewrites the table's marker: on which machine (CPU, cores, the load average
while the section ran) and when, or for ``NO_TIMINGS`` sections that they are deterministic.

A table in ``docs/`` sits between ``<!-- table: scripts/doc_tables.py SECTION ... -->`` and
``<!-- /table -->``. Each section (the package ``scripts/doc_sections``) runs the command its
page names (``visadapt paper``, ``run``, ``compare``, ``sweep``, ``envelope``, ``bench`` in
this process; the measuring scripts of ``scripts/`` and ``examples/`` imported, or run when
they run at import) and formats what it writes (its JSON, CSV or result files) into the table.
``CHEAP`` sections are deterministic and take seconds: tests/test_site_tables.py compares the
committed table with a fresh one. The others take minutes; their marker says on which machine
and when they were made, and the test checks their format.
"""

from __future__ import annotations

import os
import re
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
os.environ.setdefault("MUJOCO_GL", "egl")  # the vision sections render offscreen (before mujoco loads)
os.environ.setdefault("MPLBACKEND", "Agg")

from doc_sections import batch, bench, campaigns, plants, robot, robust_runs, scripted, simulations  # noqa: E402
from doc_sections.common import ROOT  # noqa: E402

MARKER = re.compile(r"(<!-- table: scripts/doc_tables\.py ([\w-]+)[^\n]*-->\n)(.*?)(<!-- /table -->)",
                    re.S)


def _compare(name):
    def make() -> str:
        return simulations.compare(name)

    make.__doc__ = f"visadapt compare {' '.join(simulations.COMPARE[name])}"
    return make


#: section -> (page, function making its table)
SECTIONS = {
    "paper": ("docs/paper.md", simulations.paper),
    "arms": ("docs/own-arm.md", simulations.arms),
    "third-party": ("docs/own-arm.md", scripted.third_party),
    "panda-features": ("docs/comparison.md", simulations.panda_features),
    **{name: ("docs/comparison.md", _compare(name)) for name in simulations.COMPARE},
    "sweep": ("docs/envelope.md", campaigns.sweep),
    "envelope": ("docs/envelope.md", campaigns.envelope),
    "long-run": ("docs/envelope.md", simulations.long_run),
    "long-setpoint": ("docs/robust.md", scripted.long_setpoint),
    "perturbed-plants": ("docs/robust.md", plants.perturbed_plants),
    "twin": ("docs/servo.md", robot.twin),
    "aruco": ("docs/servo.md", robot.aruco),
    "franky-sim": ("docs/on_robot.md", robot.franky_sim),
    "realtime": ("docs/on_robot.md", robot.realtime),
    "bench-steps": ("docs/performance.md", bench.bench_steps),
    "bench-servo": ("docs/performance.md", bench.bench_servo),
    "reliability": ("docs/reliability.md", scripted.reliability),
    "reliability-long": ("docs/reliability.md", scripted.reliability_long),
    "vision-frames": ("docs/vision.md", scripted.vision_frames),
    "vision-loop": ("docs/vision.md", scripted.vision_loop),
    "joint-limit": ("docs/robust.md", robust_runs.joint_limit),
    "servo-lead": ("docs/robust.md", robust_runs.servo_lead),
    "servo-lead-held": ("docs/robust.md", robust_runs.servo_lead_held),
    "coordinates": ("docs/robust.md", robust_runs.coordinates),
    "full-coordinates": ("docs/robust.md", robust_runs.full_coordinates),
    "bench-simulations": ("docs/performance.md", bench.bench_simulations),
    "bench-targets": ("docs/performance.md", bench.bench_targets),
    "batch-timing": ("docs/performance.md", batch.batch_timing),
    "batch-phases": ("docs/performance.md", batch.batch_phases),
    "governor": ("docs/envelope.md", campaigns.governor),
}
#: deterministic and seconds: re-made by the test suite
CHEAP = ("paper",)
#: tables without a timing: the same on any machine (their marker says so)
NO_TIMINGS = ("reliability", "reliability-long")


def machine() -> str:
    """``AMD EPYC KVM (2 cores``: the CPU's model name, ``KVM`` under a hypervisor, the cores."""
    name, virtual = "unknown CPU", False
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name") and name == "unknown CPU":
                    name = line.split(":", 1)[1].strip()
                virtual = virtual or (line.startswith("flags") and " hypervisor" in line)
    except OSError:
        pass
    return f"{name}{' KVM' if virtual and 'KVM' not in name else ''} ({os.cpu_count()} cores"


def made(section: str, loads: tuple[float, float]) -> str | None:
    """The marker's second part: ``made on MACHINE (N cores, load A-B), DATE`` (None for the
    ``CHEAP`` sections: the test re-makes them, their marker names no machine)."""
    if section in CHEAP:
        return None
    day = time.strftime("%Y-%m-%d", time.gmtime())
    if section in NO_TIMINGS:
        return f"deterministic (no timings), made {day}"
    lo, hi = sorted(f"{v:.1f}" for v in loads)
    return f"made on {machine()}, load {lo if lo == hi else lo + '-' + hi}), {day}"


def committed(section: str) -> str:
    """The table of ``section`` as its page holds it now."""
    page, _ = SECTIONS[section]
    with open(os.path.join(ROOT, page), encoding="utf-8") as fh:
        found = [m.group(3) for m in MARKER.finditer(fh.read()) if m.group(2) == section]
    if len(found) != 1:
        raise SystemExit(f"{page}: {len(found)} tables of section {section!r} (expected 1)")
    return found[0]


def write(section: str, table: str, note: str | None = None) -> None:
    """Replace the table of ``section`` in its page (atomically); ``note``: the marker's new
    second part (:func:`made`)."""
    page, _ = SECTIONS[section]
    path = os.path.join(ROOT, page)
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    def replace(m):
        if m.group(2) != section:
            return m.group(0)
        marker = m.group(1) if note is None else f"<!-- table: scripts/doc_tables.py {section}; {note} -->\n"
        return marker + table + m.group(4)

    text = MARKER.sub(replace, text)
    with open(path + ".tmp", "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(path + ".tmp", path)


def main(argv=None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args == ["--list"]:
        for name, (page, fn) in SECTIONS.items():
            print(f"{name:32s} {page:22s} {(fn.__doc__ or '').splitlines()[0]}")
        return 0
    update = "--write" in args
    names = [a for a in args if a != "--write"]
    unknown = [n for n in names if n not in SECTIONS]
    if unknown:
        print(f"doc_tables: unknown section {unknown[0]!r}; valid: {', '.join(SECTIONS)}", file=sys.stderr)
        return 2
    for name in names:
        before, start = os.getloadavg()[0], time.perf_counter()
        table = SECTIONS[name][1]()
        print(f"{name} ({time.perf_counter() - start:.0f} s):\n{table}", flush=True)
        if update:
            write(name, table, made(name, (before, os.getloadavg()[0])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
