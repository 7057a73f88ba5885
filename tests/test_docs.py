"""Documentation that can go stale is checked: CITATION.cff against the CFF 1.2.0 schema,
the README's BibTeX, the output contract (docs/outputs.md), docs/scenario.md against the code,
the commented example scenario, the docstrings the API reference is made from, and that no
doc cites a commit, an issue or a work session (the site build itself: tests/test_site.py)."""

from __future__ import annotations

import importlib
import inspect
import json
import os
import pkgutil
import re

import numpy as np
import pytest

import visadapt
from visadapt.experiments.scenarios import reference
from visadapt.experiments.scenarios.config import GAIN_KEYS, SCHEMA, load_scenario_file
from visadapt.runtime.result import EXTRA_SUMMARY_KEYS, SUMMARY_KEYS, SimulationResult

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
OUTPUTS = open(os.path.join(ROOT, "docs", "outputs.md"), encoding="utf-8").read()

# -- citation -------------------------------------------------------------------------------


def _cff():
    yaml = pytest.importorskip("yaml")  # PyYAML (through dask, in the dev extra)
    with open(os.path.join(ROOT, "CITATION.cff"), encoding="utf-8") as fh:
        return yaml.safe_load(fh)


def _schema():
    # the CFF 1.2.0 schema as shipped in the cffconvert 2.0.0 wheel (that package pins
    # jsonschema < 4, so it is not installed; its schema file is vendored instead)
    with open(os.path.join(ROOT, "tests", "data", "cff-1.2.0.schema.json"), encoding="utf-8") as fh:
        return json.load(fh)


def test_citation_cff_is_valid_cff_1_2_0():
    jsonschema = pytest.importorskip("jsonschema")
    cff = _cff()
    jsonschema.validate(cff, _schema(), cls=jsonschema.Draft7Validator)
    assert cff["cff-version"] == "1.2.0" and cff["authors"]
    assert cff["version"] == visadapt.__version__
    paper = cff["preferred-citation"]
    assert paper["title"] == "Passivity-Based Adaptive Control for Visually Servoed Robotic Systems"
    assert paper["authors"][0]["family-names"] == "Wang"


def test_the_schema_check_can_fail():
    jsonschema = pytest.importorskip("jsonschema")
    cff = _cff()
    del cff["authors"]  # the issue's finding: CFF 1.2.0 requires top-level authors
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(cff, _schema(), cls=jsonschema.Draft7Validator)
    cff = _cff()
    cff["preferred-citation"]["doi"] = "not a doi"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(cff, _schema(), cls=jsonschema.Draft7Validator)


def test_readme_bibtex_matches_the_cff():
    block = re.search(r"```bibtex\n(.*?)```", README, re.S)
    assert block, "no BibTeX block in the README"
    entry = block.group(1)
    fields = dict(re.findall(r"^\s*(\w+)\s*=\s*\{(.*)\},?\s*$", entry, re.M))
    paper = _cff()["preferred-citation"]
    assert fields["title"].strip("{}") == paper["title"]
    author = paper["authors"][0]
    assert fields["author"] == f"{author['family-names']}, {author['given-names']}"
    assert entry.count("{") == entry.count("}")
    # nothing is cited that the paper text does not give
    for key in ("doi", "journal", "year", "volume"):
        assert (key in fields) == (key in paper), key


# -- output contract ------------------------------------------------------------------------


def _section(title):
    m = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", OUTPUTS, re.S | re.M)
    assert m, title
    return m.group(1)


def test_output_contract_documents_every_summary_key_and_array():
    text = _section("Output contract")
    for key in SUMMARY_KEYS + EXTRA_SUMMARY_KEYS:
        assert f"`{key}`" in text, key
    arrays = [f.name for f in SimulationResult.__dataclass_fields__.values()
              if f.name not in ("status", "metadata")]
    for name in [*arrays, "status", "metadata"]:
        assert f"`{name}`" in text, name
    # every array row gives a shape
    for name in arrays:
        row = re.search(rf"^\| [^|]*`{name}`[^|]*\|[^\n]*", text, re.M)
        assert row and re.search(r"\(T[,)]", row.group(0)), name


# -- scenario reference ---------------------------------------------------------------------


def test_scenario_reference_names_every_key():
    doc = {s: set(keys) for s, keys in reference.KEYS.items()}
    code = {s: set(keys) for s, keys in SCHEMA.items()} | {"controller.gains": set(GAIN_KEYS)}
    assert doc == code


def test_docs_scenario_md_is_current():
    with open(os.path.join(ROOT, "docs", "scenario.md"), encoding="utf-8") as fh:
        assert fh.read() == reference.markdown(), (
            "regenerate: python -m visadapt.experiments.scenarios.reference docs/scenario.md")


def test_example_scenario_is_commented_and_settles_before_the_last_5_s():
    path = os.path.join(ROOT, "examples", "panda.toml")
    text = open(path, encoding="utf-8").read()
    assert sum(1 for line in text.splitlines() if "#" in line) >= 20
    sc, opts = load_scenario_file(path)
    from visadapt.experiments.scenarios.base import run

    res = run(sc, opts["controllers"][0])
    s = res.summary()
    assert s["status"] == "ok" and s["task_initial_error_px"] == pytest.approx(40.0, abs=0.5)
    # the window of rms_error_last_5s_px starts after the start-up transient
    window = res.t >= res.t[-1] - 5.0
    early = res.error_norm[(res.t >= 1.0) & (res.t < 5.0)]
    assert s["rms_error_last_5s_px"] < 0.5 < np.sqrt(np.mean(early ** 2))
    assert res.t[window][0] > 10.0
    assert "0.279 px" in text and f"{s['rms_error_last_5s_px']:.3f} px" in text


# -- docstrings of the API reference ------------------------------------------------------

#: packages being rewritten by another engineer (documented there)
SKIP = ("visadapt.laws", "visadapt.adaptation", "visadapt.regressors")
#: public members without a docstring, in files this change may not touch (robot.py)
UNDOCUMENTED_ELSEWHERE: set[str] = set()
#: numeric arguments whose docstring names no unit, in files this change may not touch
NO_UNIT_ELSEWHERE: set[str] = set()
UNIT = re.compile(r"\[[^\]]*(px|m|s|rad|N|kg|Hz|deg|frames|1/s|%)[^\]]*\]|dimensionless|fraction")
NUMERIC_NAMES = ("t", "duration", "dt", "time_s", "fps", "period", "radius", "depth")


def _public_objects():
    names = ["visadapt"] + [m.name for m in pkgutil.walk_packages(visadapt.__path__, "visadapt.")
                            if not any(p.startswith("_") for p in m.name.split("."))]
    for mname in names:
        if mname.startswith(SKIP):
            continue
        mod = importlib.import_module(mname)
        for n in getattr(mod, "__all__", None) or [n for n in vars(mod) if not n.startswith("_")]:
            obj = getattr(mod, n)
            if not (inspect.isclass(obj) or inspect.isfunction(obj)) or obj.__module__ != mname:
                continue
            yield f"{mname}.{n}", obj
            if inspect.isclass(obj):
                for an, a in vars(obj).items():
                    if an.startswith("_"):
                        continue
                    f = a.fget if isinstance(a, property) else getattr(a, "__func__", a)
                    if inspect.isfunction(f):
                        yield f"{mname}.{n}.{an}", f


def test_every_public_class_and_function_has_a_docstring():
    objs = list(_public_objects())
    assert len(objs) > 150
    missing = set()
    for full, obj in objs:
        doc = obj.__dict__.get("__doc__") if inspect.isclass(obj) else obj.__doc__
        if not doc or not doc.strip() or doc.startswith(full.rsplit(".", 1)[-1] + "("):
            missing.add(full)
    assert missing <= UNDOCUMENTED_ELSEWHERE, sorted(missing - UNDOCUMENTED_ELSEWHERE)


def test_numeric_arguments_have_units_in_the_docstring():
    no_unit = set()
    for full, obj in _public_objects():
        if inspect.isclass(obj):
            continue
        params = [p for p in inspect.signature(obj).parameters.values() if p.name not in ("self", "cls")]
        numeric = [p for p in params if p.annotation in (float, "float", "float | None")
                   or p.name in NUMERIC_NAMES]
        if numeric and not UNIT.search(obj.__doc__ or ""):
            no_unit.add(full)
    assert no_unit <= NO_UNIT_ELSEWHERE, sorted(no_unit - NO_UNIT_ELSEWHERE)


# -- history in git, not in docstrings ----------------------------------------------------

SRC = os.path.join(ROOT, "src", "visadapt")
# a commit named as such ("commit 1a2b3c4", "at 1a2b3c4", "1a2b3c4..5d6e7f8") or an issue
HASH = r"(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}\b"  # a hex word with a letter (not a plain number)
HISTORY = re.compile(rf"\b(?:commits?|at|since|before|after|sources of)\s+{HASH}"
                     rf"|\b{HASH}\s*(?:\.\.|-)\s*{HASH}"
                     r"|\bissues?\s+#?\d+", re.I)


def _module_docstrings():
    import ast

    for folder, _, files in os.walk(SRC):
        for name in sorted(files):
            if name.endswith(".py"):
                path = os.path.join(folder, name)
                with open(path, encoding="utf-8") as fh:
                    yield os.path.relpath(path, ROOT), ast.get_docstring(ast.parse(fh.read())) or ""


def test_no_module_docstring_cites_a_commit_or_an_issue():
    found = {path: HISTORY.findall(doc) for path, doc in _module_docstrings()}
    assert len(found) > 100
    assert not {p: hits for p, hits in found.items() if hits}


#: work-session talk: a helper's name, "re-measured after ...", "at an earlier commit", a session
SESSION = re.compile(r"\bsession's\b|\bwork session\b|\bhelper[- ]?\d+|\bre-measured after\b"
                     r"|\bat an earlier commit\b|\bthis issue\b", re.I)


def doc_files():
    """README.md and every markdown page under docs/."""
    yield os.path.join(ROOT, "README.md")
    for folder, _, names in os.walk(os.path.join(ROOT, "docs")):
        for name in sorted(names):
            if name.endswith(".md"):
                yield os.path.join(folder, name)


def history_in(text: str) -> list[str]:
    """What in ``text`` cites a commit, an issue or a work session."""
    return HISTORY.findall(text) + SESSION.findall(text)


def test_no_doc_cites_a_commit_or_a_work_session():
    found = {}
    paths = list(doc_files())
    assert len(paths) >= 14
    for path in paths:
        with open(path, encoding="utf-8") as fh:
            hits = history_in(fh.read())
        if hits:
            found[os.path.relpath(path, ROOT)] = hits
    assert not found


def test_the_doc_history_check_can_fail():
    for text in ("the 3-point cause, found by helper-10's diagnosis", "re-measured after the fix",
                 "it read 0.77 px at an earlier commit", "in this session's runs",
                 "measured at commit 70a7523", "since issue 12", "without this issue's observer"):
        assert history_in(text), text
    for text in ("the servo loop's session of 20 s", "a helper function", "measured with the fix"):
        assert not history_in(text), text


def test_the_history_check_can_fail():
    for text in ("measured at commit 70a7523", "re-run at 5feb378", "maps at 7dee7c8-5feb378",
                 "since issue 12", "(issue #13)"):
        assert HISTORY.search(text), text
    for text in ("a 64-bit seed", "the deadbeef marker", "issued commands", "1e-6 at 30 Hz",
                 "at 1000000 steps"):
        assert not HISTORY.search(text), text
