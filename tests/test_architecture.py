"""The house rules: which package may import which, read from every import of the source.

Every module of ``src/visadapt`` is parsed with :mod:`ast`; every import counts, at the top of
the file or inside a function, absolute or relative (resolved against the module's package).
An imported name that is a submodule counts as an import of that submodule.

The layers, from the ground up (a package may import the ones below it, never one above):

* the math: ``_numerics`` (private backend), ``model``, ``camera``, ``regressors``,
  ``adaptation``, ``laws``: the paper, with no loop, simulator, viewer, experiment or CLI;
* ``runtime``: what both closed loops share (target, frames, prediction, guard, controller
  port, run record and files), above the math, with no plant;
* the two loops, side by side: ``servo`` (the deployment loop) and ``sim`` (the simulator),
  and ``vision`` (a rendered camera, a source of frames); none of them imports another;
* ``viz`` (views of a run), ``experiments`` (scenarios, baselines, comparisons, benches);
* ``cli`` on top; only ``cli`` imports ``cli``.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "visadapt"

MATH = ("_numerics", "model", "camera", "regressors", "adaptation", "laws")
LOOPS_AND_ABOVE = ("runtime", "servo", "drivers", "sim", "vision", "viz", "experiments", "cli")
#: what each package must never import (besides the rules for the math and the CLI)
NEVER = {
    "runtime": ("servo", "drivers", "sim", "vision", "viz", "experiments", "cli"),
    "drivers": ("runtime", "servo", "sim", "vision", "viz", "experiments", "cli"),
    "servo": ("sim", "vision", "viz", "experiments", "cli"),
    "sim": ("servo", "drivers", "vision", "viz", "experiments", "cli"),
    "vision": ("servo", "sim", "viz", "experiments", "cli"),
    "viz": ("servo", "sim", "vision", "experiments", "cli"),
}
#: loose top-level modules allowed besides these two, at most
LOOSE_ALWAYS = ("__init__", "errors")
MAX_LOOSE = 4


@dataclass(frozen=True)
class Import:
    """One imported module (and the name taken from it, when not a module) at a line."""

    importer: str
    target: str
    name: str | None
    line: int


def module_name(path: Path, root: Path = SRC) -> str:
    """``visadapt.a.b`` of ``root/a/b.py`` (``root/a/__init__.py``: ``visadapt.a``)."""
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def parse_imports(module: str, source: str, is_package: bool, known: set[str]) -> list[Import]:
    """Every import of ``visadapt`` in ``source`` (all of them: function-level ones too)."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [Import(module, a.name, None, node.lineno) for a in node.names
                    if a.name.split(".")[0] == "visadapt"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if is_package else module.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "visadapt":
                continue
            for a in node.names:
                sub = f"{target}.{a.name}"
                out.append(Import(module, sub, None, node.lineno) if sub in known
                           else Import(module, target, a.name, node.lineno))
    return out


def read_house(root: Path = SRC) -> dict[str, list[Import]]:
    """``{module: its imports}`` for every module under ``root``."""
    paths = {module_name(p, root): p for p in sorted(root.rglob("*.py"))}
    known = set(paths)
    return {m: parse_imports(m, p.read_text(encoding="utf-8"), p.name == "__init__.py", known)
            for m, p in paths.items()}


def package(module: str) -> str:
    """The first-level sub-package of ``visadapt`` that holds ``module`` (a loose top-level
    module is its own; ``visadapt`` itself is ``""``)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def package_graph(house: dict[str, list[Import]]) -> dict[str, set[str]]:
    """``{package: the packages it imports}`` (``visadapt/__init__.py``, the public face, left out)."""
    graph: dict[str, set[str]] = {}
    for module, imports in house.items():
        a = package(module)
        if not a:
            continue
        graph.setdefault(a, set())
        for imp in imports:
            b = package(imp.target)
            if b and b != a:
                graph[a].add(b)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The cycles of ``graph`` (one per strongly connected component of 2 or more nodes, and
    self-loops), each as a sorted list."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph.get(v, ()):
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def forbidden(house, importers, targets) -> list[str]:
    """``importer -> target: name (line)`` for every import from a package of ``importers``
    into a package of ``targets``."""
    return [f"{i.importer} -> {i.target}{':' + i.name if i.name else ''} (line {i.line})"
            for imports in house.values() for i in imports
            if package(i.importer) in importers and package(i.target) in targets
            and package(i.target) != package(i.importer)]


def private_across(house) -> list[str]:
    """Imports of a ``_private`` module-level name across a package border (the name's
    package differs from the importer's). A package named with an underscore (``_numerics``)
    is private to visadapt, not to itself: importing from it is allowed."""
    return [f"{i.importer} -> {i.target}.{i.name} (line {i.line})"
            for imports in house.values() for i in imports
            if i.name and i.name.startswith("_") and not i.name.startswith("__")
            and package(i.importer) != package(i.target)]


def loose_modules(root: Path = SRC) -> list[str]:
    """The loose top-level modules of the package besides ``__init__`` and ``errors``."""
    return sorted(p.stem for p in root.glob("*.py") if p.stem not in LOOSE_ALWAYS)


# -- the rules on the house as it stands ------------------------------------------------------


@pytest.fixture(scope="module")
def house():
    return read_house()


def test_every_import_is_read(house):
    """Function-level and relative imports are among those read (the rules would miss them)."""
    inner = [i for i in house["visadapt.cli.run"] if i.target.startswith("visadapt.")]
    assert inner, "no import of visadapt read in cli/run.py"
    assert len(house) > 80


def test_package_graph_has_no_cycle(house):
    assert cycles(package_graph(house)) == []


def test_math_imports_no_loop_viewer_experiment_or_cli(house):
    assert forbidden(house, MATH, LOOPS_AND_ABOVE) == []


@pytest.mark.parametrize("pkg", sorted(NEVER))
def test_layers_keep_to_themselves(house, pkg):
    """runtime under both loops; servo (a real arm) never needs the simulator, sim never the
    deployment loop; neither a camera, viewer, experiment or CLI."""
    assert forbidden(house, (pkg,), NEVER[pkg]) == []


def test_only_cli_imports_cli(house):
    others = tuple(p for p in {package(m) for m in house} if p and p != "cli")
    assert forbidden(house, others, ("cli",)) == []


def test_no_private_name_crosses_a_package_border(house):
    assert private_across(house) == []


def test_few_loose_modules():
    assert len(loose_modules()) <= MAX_LOOSE, loose_modules()


# -- each rule can fail -----------------------------------------------------------------------

KNOWN = {"visadapt.laws.law", "visadapt.sim", "visadapt.sim.plant", "visadapt.cli",
         "visadapt.cli.common", "visadapt.servo.loop", "visadapt.experiments.sweep"}


def fixture_house(**sources: str) -> dict[str, list[Import]]:
    """A house of modules given as source strings (``laws__law="..."`` is visadapt.laws.law)."""
    return {f"visadapt.{k.replace('__', '.')}": parse_imports(
        f"visadapt.{k.replace('__', '.')}", src, False, KNOWN) for k, src in sources.items()}


def test_a_function_level_relative_import_of_the_simulator_breaks_the_math_rule():
    h = fixture_house(laws__law="import numpy\n\ndef f():\n    from ..sim import plant\n")
    assert forbidden(h, MATH, LOOPS_AND_ABOVE) == ["visadapt.laws.law -> visadapt.sim.plant (line 4)"]


def test_a_cycle_is_found():
    h = fixture_house(servo__loop="from ..experiments.sweep import x\n",
                      experiments__sweep="def f():\n    from visadapt.servo.loop import ServoLoop\n")
    assert cycles(package_graph(h)) == [["experiments", "servo"]]


def test_servo_importing_the_simulator_is_found():
    h = fixture_house(servo__loop="from ..sim.plant import Plant\n")
    assert forbidden(h, ("servo",), NEVER["servo"]) == ["visadapt.servo.loop -> visadapt.sim.plant:Plant (line 1)"]


def test_cli_imported_from_outside_is_found():
    h = fixture_house(experiments__sweep="def f():\n    from ..cli import common\n")
    assert forbidden(h, ("experiments",), ("cli",)) == ["visadapt.experiments.sweep -> visadapt.cli.common (line 2)"]


def test_a_private_name_across_a_border_is_found():
    h = fixture_house(cli__common="from ..sim.plant import _limits, make_plant\n",
                      sim__plant="from . import _limits\nfrom .plant import _x\n")
    assert private_across(h) == ["visadapt.cli.common -> visadapt.sim.plant._limits (line 1)"]


def test_too_many_loose_modules_are_found(tmp_path):
    for name in ("__init__", "errors", "a", "b", "c", "d", "e"):
        (tmp_path / f"{name}.py").write_text("")
    assert len(loose_modules(tmp_path)) == 5 > MAX_LOOSE


def test_every_kernel_module_is_compiled():
    """The compiled backend compiles the modules of ``KERNEL_MODULES``: every module that
    marks a :func:`kernel` must be listed there, and every listed one must exist."""
    from visadapt._numerics.jit import KERNEL_MODULES

    marked = set()
    for path in SRC.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef) and any(
                    getattr(d, "id", None) == "kernel" for d in node.decorator_list):
                marked.add(module_name(path))
    assert marked == set(KERNEL_MODULES)


def test_importing_visadapt_loads_nothing_until_a_name_is_used():
    """``import visadapt`` loads no numpy, Pinocchio, SciPy or Numba (its public names import
    their modules on first use); every name of ``__all__`` resolves, an unknown one is an
    AttributeError naming it."""
    import os
    import subprocess
    import sys

    src = str(Path(__file__).resolve().parents[1] / "src")
    code = ("import sys, visadapt\n"
            "heavy = ('numpy', 'pinocchio', 'scipy', 'numba')\n"
            "print(sorted(m for m in heavy if m in sys.modules))\n"
            "print(all(getattr(visadapt, n) is not None for n in visadapt.__all__))\n"
            "print(sorted(set(visadapt.__all__) - set(dir(visadapt))))\n"
            "print('scipy' in sys.modules)\n"
            "try:\n    visadapt.nothing\nexcept AttributeError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env=dict(os.environ, PYTHONPATH=src))
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[:3] == ["[]", "True", "[]"]
    assert lines[3] == "False"  # the laws and the servo loop load without SciPy
    assert "nothing" in lines[4]
