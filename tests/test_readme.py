"""Every README code block runs: python blocks are executed (in a scratch folder), and every
``visadapt ...`` command of the shell blocks is parsed by the CLI (so flags stay real)."""

from __future__ import annotations

import os
import re
import shlex

import pytest

from visadapt.cli import build_parser

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BLOCK = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)


def _readme():
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as fh:
        return fh.read()


def blocks(lang):
    return [body for kind, body in BLOCK.findall(_readme()) if kind == lang]


def claimed_output(index):
    """The text of "It prints `...`" right after python block ``index`` (or None)."""
    text = _readme()
    spans = [m for m in BLOCK.finditer(text) if m.group(1) == "python"]
    after = text[spans[index].end():spans[index].end() + 200]
    m = re.match(r"\s*It prints `([^`]*)`", after)
    return m.group(1) if m else None


def test_readme_has_code_blocks():
    assert blocks("python") and blocks("bash")


@pytest.mark.slow
@pytest.mark.parametrize("index", range(len(blocks("python"))))
def test_python_block_runs(index, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    code = blocks("python")[index]
    exec(compile(code, f"README.md python block {index}", "exec"), {"__name__": "__readme__"})
    claim = claimed_output(index)
    if claim is not None:  # the README says what the block prints: it must
        assert claim in capsys.readouterr().out


def test_shell_blocks_use_real_visadapt_commands():
    parser = build_parser()
    commands = 0
    for body in blocks("bash"):
        for line in body.splitlines():
            line = line.split("#")[0].strip()
            for part in re.split(r"&&|;", line):
                words = shlex.split(part)
                if words and os.path.basename(words[0]) == "visadapt":
                    parser.parse_args(words[1:])
                    commands += 1
    assert commands >= 1
