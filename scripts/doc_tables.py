"""Write the documentation's tables of measured numbers, so that none is copied by hand.

    python scripts/doc_tables.py --list                 # the sections and the page of each
    python scripts/doc_tables.py SECTION [...]          # print the tables
    python scripts/doc_tables.py SECTION [...] --write  # and replace them in their pages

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

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from doc_sections import bench, campaigns, robot, scripted, simulations  # noqa: E402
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
    "twin": ("docs/servo.md", robot.twin),
    "aruco": ("docs/servo.md", robot.aruco),
    "franky-sim": ("docs/on_robot.md", robot.franky_sim),
    "realtime": ("docs/on_robot.md", robot.realtime),
    "bench-steps": ("docs/performance.md", bench.bench_steps),
    "bench-scaling": ("docs/performance.md", bench.bench_scaling),
    "bench-simulations": ("docs/performance.md", bench.bench_simulations),
    "bench-servo": ("docs/performance.md", bench.bench_servo),
    "reliability": ("docs/reliability.md", scripted.reliability),
    "reliability-long": ("docs/reliability.md", scripted.reliability_long),
    "vision-frames": ("docs/vision.md", scripted.vision_frames),
    "vision-loop": ("docs/vision.md", scripted.vision_loop),
}
#: deterministic and seconds: re-made by the test suite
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
    """Replace the table of ``section`` in its page (atomically)."""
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
            print(f"{name:32s} {page:22s} {(fn.__doc__ or '').splitlines()[0]}")
        return 0
    update = "--write" in args
    names = [a for a in args if a != "--write"]
    unknown = [n for n in names if n not in SECTIONS]
    if unknown:
        print(f"doc_tables: unknown section {unknown[0]!r}; valid: {', '.join(SECTIONS)}", file=sys.stderr)
        return 2
    for name in names:
        table = SECTIONS[name][1]()
        print(f"{name}:\n{table}", flush=True)
        if update:
            write(name, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
