"""The README is the front door: at most 300 lines, one picture that exists, the two set-up
commands CI runs, a Python example of about ten lines, and links that resolve (into docs/, the
site's pages). Its code blocks run in tests/test_site_blocks.py."""

from __future__ import annotations

import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as _fh:
    README = _fh.read()
SETUP = ('bash scripts/install.sh --dev && .venv/bin/visadapt paper',
         '.venv/bin/python -m pytest -n auto -m "not realtime" && .venv/bin/python -m pytest -m realtime')


def test_readme_is_at_most_300_lines():
    assert len(README.splitlines()) <= 300


def test_readme_has_one_picture_that_exists():
    pictures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", README)
    assert len(pictures) == 1
    assert os.path.isfile(os.path.join(ROOT, pictures[0]))


def test_readme_links_resolve():
    links = [t for t in re.findall(r"\]\(([^)]+)\)", README) if not t.startswith(("http", "#"))]
    assert len(links) >= 10
    for target in links:
        assert os.path.exists(os.path.join(ROOT, target.split("#")[0])), target


def test_readme_links_into_every_page_of_the_site():
    pages = [n for n in os.listdir(os.path.join(ROOT, "docs")) if n.endswith(".md")]
    linked = set(re.findall(r"\]\(docs/([\w.-]+\.md)", README))
    assert set(pages) - linked <= {"index.md", "changelog.md"}, sorted(set(pages) - linked)


def test_readme_gives_the_two_setup_commands_ci_runs():
    with open(os.path.join(ROOT, ".ci", "run"), encoding="utf-8") as fh:
        ci = fh.read().splitlines()
    for command in SETUP:
        assert any(line.startswith(command) for line in README.splitlines()), command
        assert command in ci, command


def test_readme_python_example_is_about_ten_lines():
    block = re.search(r"```python\n(.*?)```", README, re.S).group(1)
    code = [line for line in block.splitlines() if line.strip()]
    assert 6 <= len(code) <= 12, len(code)
