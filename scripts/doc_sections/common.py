"""What every section shares: the markdown table, number formats, ``visadapt`` in this process,
a script of ``scripts/`` or ``examples/`` as a module, and a JSON or CSV file read back."""

from __future__ import annotations

import csv
import functools
import importlib.util
import json
import os
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
LAWS = ("inverse-jacobian", "transpose-jacobian", "kinematic")
LAW_HEADER = ("inverse-Jacobian", "transpose-Jacobian", "kinematic")


def header(*names):
    """Mark a section function with the header of the table it makes (``fn.header``: the test
    checks the committed table's header against it without running the section)."""
    def mark(fn):
        fn.header = names
        return fn
    return mark


def row(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def table(header, rows) -> str:
    """A markdown table: ``header`` and ``rows`` (lists of cells), a line each."""
    return "\n".join([row(header), "|" + "---|" * len(header), *(row(r) for r in rows)]) + "\n"


def px(value, digits: int = 3) -> str:
    """``value`` [px] as ``0.123 px`` (``-`` for None)."""
    return "-" if value is None else f"{value:.{digits}f} px"


def percent(ok: int, n: int) -> str:
    return f"{round(100 * ok / max(n, 1))} %"


def bold(text: str, on: bool = True) -> str:
    return f"**{text}**" if on else text


def cli(argv, ok=(0, 3, 4)) -> int:
    """``visadapt ARGV`` in this process; stops on a refused command (exit code not in ``ok``)."""
    from visadapt.cli.main import main

    code = main(list(argv))
    if code not in ok:
        raise SystemExit(f"doc_tables: 'visadapt {' '.join(argv)}' exited with {code}")
    return code


def cli_file(argv, name: str, flag: str = "--out", ok=(0, 3, 4)) -> str:
    """``visadapt ARGV`` in this process, writing into a scratch folder: the text of the file
    ``name`` it wrote there. ``flag`` is ``--out`` (the folder) or one that takes the file's
    path (``--json``)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, name)
        cli([*argv, flag, tmp if flag == "--out" else path], ok=ok)
        with open(path, encoding="utf-8") as fh:
            return fh.read()


def _value(text: str):
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    try:
        return float(text)
    except ValueError:
        return text


def csv_rows(text: str) -> list[dict]:
    """The rows of a CSV file's text, numbers as float and ``True`` / ``False`` as bool."""
    return [{k: _value(v) for k, v in r.items()} for r in csv.DictReader(text.splitlines())]


def json_of(text: str):
    return json.loads(text)


@functools.cache
def script(relpath: str):
    """The module of a script under the repository (``scripts/third_party.py``), imported once."""
    path = os.path.join(ROOT, relpath)
    name = "doc_script_" + os.path.splitext(os.path.basename(path))[0]
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
