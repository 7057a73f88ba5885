"""Numbers that cannot drift: every table of measured numbers in README.md and docs/ sits
between a ``<!-- table: ... -->`` marker naming what wrote it and ``<!-- /table -->``.

* ``scripts/doc_tables.py SECTION``: the script knows the section; the cheap ones (``paper``)
  are re-made here and must equal the committed table; the others say on which machine and
  when they were made;
* any other marker names a ``visadapt`` command or a ``python scripts/...`` script that exists,
  and says on which machine (or that the numbers are deterministic) and when."""

from __future__ import annotations

import os
import re
import shlex
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
import doc_tables  # noqa: E402

OPEN = re.compile(r"^<!-- table: ([^;\n]*?)(?:; ([^\n]*?))? -->$")
#: a cell that is a measurement: a value with a unit of the runs, a percentage, a success count
MEASURED = re.compile(r"^[-\d.e]+ ?(px|µs|us|ms|s|N m|%)(\W|$)|^\d+/\d+ \(")
MADE = re.compile(r"(made on .+|deterministic .+), (made )?\d{4}-\d{2}-\d{2}$")


def doc_files():
    yield os.path.join(ROOT, "README.md")
    for folder, _, names in os.walk(os.path.join(ROOT, "docs")):
        yield from (os.path.join(folder, n) for n in sorted(names) if n.endswith(".md"))


def tables(text: str) -> list[dict]:
    """Every markdown table of ``text``: its lines, the marker above it (or None) and whether a
    closing marker follows it."""
    lines = text.split("\n")
    found, i = [], 0
    while i < len(lines):
        if lines[i].startswith("|") and i + 1 < len(lines) and re.match(r"^\|( ?-+ ?\|)+$", lines[i + 1]):
            end = i
            while end + 1 < len(lines) and lines[end + 1].startswith("|"):
                end += 1
            marker = OPEN.match(lines[i - 1]) if i else None
            found.append({"line": i + 1, "rows": lines[i:end + 1], "marker": marker,
                          "closed": end + 1 < len(lines) and lines[end + 1] == "<!-- /table -->"})
            i = end + 1
        else:
            i += 1
    return found


def problems(table: dict) -> list[str]:
    """Why a table breaks the rule (empty when it keeps it)."""
    cells = [c.strip(" *") for row in table["rows"][2:] for c in row.replace("\\|", "").split("|")]
    measured = any(MEASURED.search(c) for c in cells)
    marker = table["marker"]
    if marker is None:
        return ["measured numbers without a <!-- table: ... --> marker"] if measured else []
    out = [] if table["closed"] else ["no <!-- /table --> after it"]
    width = table["rows"][0].replace("\\|", "").count("|")
    out += [f"row {k} has another column count" for k, row in enumerate(table["rows"])
            if row.replace("\\|", "").count("|") != width]
    words = shlex.split(marker.group(1))
    if words[:2] == ["scripts/doc_tables.py"] + words[1:2] and len(words) == 2:
        if words[1] not in doc_tables.SECTIONS:
            out.append(f"scripts/doc_tables.py knows no section {words[1]!r}")
        if words[1] not in doc_tables.CHEAP and not MADE.search(marker.group(2) or ""):
            out.append("an expensive table that does not say on which machine and when")
        return out
    if words[0] == "python":
        if not os.path.isfile(os.path.join(ROOT, words[1])):
            out.append(f"no script {words[1]}")
    elif words[0] != "visadapt":
        out.append(f"{marker.group(1)!r} is neither scripts/doc_tables.py, a script nor visadapt")
    if not MADE.search(marker.group(2) or ""):
        out.append("does not say on which machine and when")
    return out


def test_every_measured_table_names_what_wrote_it():
    found, marked = {}, 0
    for path in doc_files():
        with open(path, encoding="utf-8") as fh:
            for table in tables(fh.read()):
                marked += table["marker"] is not None
                for problem in problems(table):
                    found.setdefault(f"{os.path.relpath(path, ROOT)}:{table['line']}", []).append(problem)
    assert marked >= 20
    assert not found


def test_the_table_check_can_fail():
    bad = tables("text\n| law | RMS |\n|---|---|\n| kinematic | 0.441 px |\n\nmore\n"
                 "<!-- table: scripts/doc_tables.py no-such-section -->\n| a | b |\n|---|---|\n| 1 | 2 |\n"
                 "<!-- /table -->\n<!-- table: scripts/doc_tables.py arms -->\n| a |\n|---|\n| 1 % |\n"
                 "<!-- /table -->\n<!-- table: python scripts/nope.py; made on X, 2026-01-01 -->\n"
                 "| a | b |\n|---|---|\n| 1 | 2 | 3 |\n")
    assert [bool(problems(t)) for t in bad] == [True, True, True, True]
    good = tables("<!-- table: visadapt bench; made on AMD EPYC KVM (2 cores), 2026-12-23 -->\n"
                  "| a | b |\n|---|---|\n| 1 µs | 2 |\n<!-- /table -->\n")
    assert problems(good[0]) == []


def test_doc_tables_knows_every_section_it_writes():
    for name, (page, fn) in doc_tables.SECTIONS.items():
        assert callable(fn) and os.path.isfile(os.path.join(ROOT, page)), name
        doc_tables.committed(name)  # exactly one table of that section on its page


@pytest.mark.slow
@pytest.mark.parametrize("section", doc_tables.CHEAP)
def test_cheap_tables_equal_what_the_script_writes(section, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    assert doc_tables.committed(section) == doc_tables.SECTIONS[section][1](), (
        f"regenerate: python scripts/doc_tables.py {section} --write")
