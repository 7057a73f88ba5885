"""README code blocks: python blocks are executed (in a scratch folder); every ``visadapt ...``
command of the shell blocks is parsed by the CLI (so flags stay real), is spelled with the
venv prefix (``.venv/bin/visadapt``, as the set-up leaves it: bare ``visadapt`` is not on
PATH), writes into its own output folder (so a block's lines never refuse each other), and
(slow) runs verbatim but shortened to 1 s, twice (a rerun replaces the first run)."""

from __future__ import annotations

import os
import re
import shlex

import pytest

from visadapt.cli.main import build_parser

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


def shell_commands():
    """``(words, args)`` of every ``visadapt ...`` command of the README's shell blocks."""
    parser = build_parser()
    found = []
    for body in blocks("bash"):
        for line in body.splitlines():
            line = line.split("#")[0].strip()
            for part in re.split(r"&&|;", line):
                words = shlex.split(part)
                if words and os.path.basename(words[0]) == "visadapt":
                    found.append((words, parser.parse_args(words[1:])))
    return found


def _out_folder(args):
    """The folder a parsed command writes into (its --out, else its default), or None."""
    if getattr(args, "out", None):
        return os.path.normpath(args.out)
    if args.command == "paper":
        return os.path.join("out", "paper")
    if args.command == "run":
        source = args.robot or args.urdf or args.scenario
        return os.path.join("out", os.path.splitext(os.path.basename(source))[0])
    return None


def test_shell_blocks_use_real_visadapt_commands():
    commands = shell_commands()
    assert len(commands) >= 3
    for words, _ in commands:  # runnable as written right after scripts/install.sh
        assert words[0] == ".venv/bin/visadapt", words
    folders = [f for f in (_out_folder(args) for _, args in commands) if f is not None]
    assert len(folders) == len(set(folders)), folders


@pytest.mark.slow
def simulating_commands():
    """The README's ``paper`` and ``run`` commands (the others are parsed above)."""
    return [c for c in shell_commands() if c[1].command in ("paper", "run")]


@pytest.mark.parametrize("index", range(len(simulating_commands())))
def test_shell_block_command_runs_and_reruns(index, tmp_path, monkeypatch):
    from visadapt.cli.main import main

    words, args = simulating_commands()[index]
    for extra in (("--plant",), ("--vision",)):
        if any(w in words for w in extra):
            pytest.importorskip("mujoco" if extra[0] == "--plant" else "cv2")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    argv = [*words[1:], "--duration", "1", "--quiet"]
    first = main(argv)
    assert first in (0, 3, 4)  # it ran (a 1 s run may be judged degraded, never refused)
    assert main(argv) == first  # the rerun replaces it
    assert os.path.isfile(os.path.join(_out_folder(args), "run.json"))
