"""The documentation site: ``mkdocs build --strict`` passes (a broken link, a missing page or a
docstring mkdocstrings cannot render fails it), the nav has the pages a reader needs, the CLI
reference is generated from the parser, and the API reference covers the public API only."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "scripts"))
sys.path.insert(0, os.path.join(ROOT, "docs", "hooks"))
import build_site  # noqa: E402
import cli_reference  # noqa: E402

pytest.importorskip("mkdocs")
pytest.importorskip("mkdocstrings")


def _nav():
    yaml = pytest.importorskip("yaml")
    with open(os.path.join(ROOT, "mkdocs.yml"), encoding="utf-8") as fh:
        text = fh.read()
    # mkdocs.yml has no custom tags: a plain load reads its nav
    return [next(iter(item.values())) for item in yaml.safe_load(text)["nav"]]


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    done = build_site.build(str(out))
    assert done.returncode == 0, done.stderr[-3000:]
    return out


@pytest.mark.slow
def test_site_builds_in_strict_mode_with_every_page(site):
    pages = _nav()
    assert len(pages) >= 10 and "api.md" in pages and "cli.md" in pages
    for page in pages:
        name = "index.html" if page == "index.md" else os.path.join(page[:-3], "index.html")
        assert (site / name).is_file(), page
    for page in sorted(os.listdir(os.path.join(ROOT, "docs"))):
        if page.endswith(".md"):  # every page is reachable from the nav
            assert page in pages, page


@pytest.mark.slow
def test_api_reference_renders_the_public_api(site):
    html = (site / "api" / "index.html").read_text(encoding="utf-8")
    for name in ("visadapt.servo.ServoLoop", "visadapt.model.load_robot", "visadapt.laws.Gains",
                 "visadapt.camera.PinholeCamera", "visadapt.drivers.Driver",
                 "visadapt.errors.VisadaptError", "visadapt.vision.MarkerDetector",
                 "visadapt.experiments.scenarios.generic.arm_scenario"):
        assert f'id="{name}"' in html, name
    for internal in ("visadapt.cli.main", "visadapt._numerics", "visadapt.sim.simulate"):
        assert f'id="{internal}' not in html, internal


@pytest.mark.slow
def test_changelog_page_includes_the_changelog(site):
    html = (site / "changelog" / "index.html").read_text(encoding="utf-8")
    with open(os.path.join(ROOT, "CHANGELOG.md"), encoding="utf-8") as fh:
        first = next(line for line in fh if line.startswith("- "))
    assert first[2:40].split("`")[0].strip() in html


def test_cli_reference_is_generated_from_the_parser():
    from visadapt.cli.main import build_parser

    text = cli_reference.cli_markdown()
    parser = build_parser()
    commands = [c for a in parser._actions if hasattr(a, "choices") and isinstance(a.choices, dict)
                for c in a.choices]
    assert len(commands) >= 7
    for name in commands:
        assert f"## visadapt {name}\n" in text, name
    for flag in ("--controller", "--noise-px", "--dask", "--driver", "--overwrite"):
        assert f"`{flag}`" in text, flag
    with open(os.path.join(ROOT, "docs", "cli.md"), encoding="utf-8") as fh:
        assert cli_reference.MARKER in fh.read()  # the page holds the marker, not a copy


def test_a_broken_link_fails_the_strict_build(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "index.md").write_text("# Home\n\nSee [the math](math.md).\n")
    (tmp_path / "mkdocs.yml").write_text("site_name: t\nstrict: true\n")
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict",
                           "--site-dir", str(tmp_path / "site")], cwd=tmp_path,
                          capture_output=True, text=True, check=False)
    assert done.returncode != 0 and "math.md" in done.stderr


def test_a_docstring_griffe_cannot_read_fails_the_strict_build(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "brokendoc.py").write_text(
        '"""A module."""\n\n\ndef f(x):\n    """Do it.\n\n    Raises:\n        ValueError, KeyError.\n    """\n')
    (tmp_path / "docs" / "index.md").write_text("# API\n\n::: brokendoc.f\n")
    (tmp_path / "mkdocs.yml").write_text(
        "site_name: t\nstrict: true\nplugins:\n  - mkdocstrings:\n      handlers:\n"
        "        python:\n          paths: [src]\n          options:\n            docstring_style: google\n")
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict",
                           "--site-dir", str(tmp_path / "site")], cwd=tmp_path,
                          capture_output=True, text=True, check=False)
    assert done.returncode != 0 and "brokendoc.py" in done.stderr
