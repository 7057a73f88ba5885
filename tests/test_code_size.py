"""Code a reader can hold: every module of ``src/visadapt`` at most :data:`MAX_MODULE_LINES`
lines, every function at most :data:`MAX_FUNCTION_LINES` lines (from ``def`` to its last
line, docstring included) and :data:`MAX_PARAMETERS` parameters (``self``/``cls`` not
counted). Read with :mod:`ast`, nothing is imported."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "src" / "visadapt"
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 80
MAX_PARAMETERS = 16

def _parameters(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    a = fn.args
    names = [p.arg for p in a.posonlyargs + a.args + a.kwonlyargs]
    names += [p.arg for p in (a.vararg, a.kwarg) if p is not None]
    return len(names) - (1 if names and names[0] in ("self", "cls") else 0)


def oversized(path: Path, source: str) -> list[str]:
    """What in ``source`` (the text of ``path``) breaks a limit, one line each."""
    rel = path.relative_to(SRC).as_posix()
    found = []
    n_lines = len(source.splitlines())
    if n_lines > MAX_MODULE_LINES:
        found.append(f"{rel}: {n_lines} lines")
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            length = node.end_lineno - node.lineno + 1
            if length > MAX_FUNCTION_LINES:
                found.append(f"{rel}:{node.lineno} {node.name}: {length} lines")
            if _parameters(node) > MAX_PARAMETERS:
                found.append(f"{rel}:{node.lineno} {node.name}: {_parameters(node)} parameters")
    return found


def test_modules_and_functions_a_reader_can_hold():
    paths = sorted(SRC.rglob("*.py"))
    assert len(paths) > 60
    found = [line for p in paths for line in oversized(p, p.read_text(encoding="utf-8"))]
    assert not found, "\n".join(found)


def test_the_size_check_can_fail():
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    params = ", ".join(f"p{i}" for i in range(MAX_PARAMETERS + 1))
    source = f"def long():\n{body}\n\n\ndef wide(self, {params}):\n    pass\n"
    found = oversized(SRC / "x.py", source)
    assert found == [f"x.py:1 long: {MAX_FUNCTION_LINES + 1} lines",
                     f"x.py:{MAX_FUNCTION_LINES + 4} wide: {MAX_PARAMETERS + 1} parameters"]
    assert oversized(SRC / "x.py", "pass\n" * (MAX_MODULE_LINES + 1)) == [
        f"x.py: {MAX_MODULE_LINES + 1} lines"]
    assert oversized(SRC / "x.py", f"def ok(self, {', '.join(f'p{i}' for i in range(16))}):\n"
                                   "    pass\n") == []
