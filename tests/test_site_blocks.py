"""Every fenced code block of README.md and docs/ runs, or says why it cannot.

A block is one of:

* ``python``: executed in a scratch folder (identical blocks once); when the text right after
  it says "It prints `...`", the output must contain that text;
* ``bash``: every command is ``.venv/bin/visadapt ...`` (runnable as written right after
  ``scripts/install.sh``), parsed by the CLI's parser, writing into its own output folder;
  the ``paper`` and ``run`` commands run, shortened to 0.5 s without figures;
* preceded by ``<!-- needs: WHAT (why) -->``: needs hardware or software a test machine has
  not (a Franka arm, a camera, a ROS installation); not run, the reason is in the marker;
* preceded by ``<!-- run-by: FILE -->``: run verbatim by that script (``.ci/run``), which must
  hold each of its lines;
* ``text``, ``toml``, ``bibtex``, ``json``: not code (other tests check the BibTeX and the
  scenario files).

A block of another language, or a shell line this test cannot run, fails."""

from __future__ import annotations

import os
import re
import shlex

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FENCE = re.compile(r"(?:^<!-- (needs|run-by):[ ]*([^\n]*?)[ ]*-->\n)?^```([\w-]*)\n(.*?)^```", re.M | re.S)
NOT_CODE = ("text", "toml", "bibtex", "json")
SHELL = ("bash", "sh", "shell")
SIMULATING = ("paper", "run")


def doc_files() -> list[str]:
    paths = [os.path.join(ROOT, "README.md")]
    for folder, _, names in os.walk(os.path.join(ROOT, "docs")):
        paths += [os.path.join(folder, n) for n in sorted(names) if n.endswith(".md")]
    return paths


def blocks(paths=None) -> list[dict]:
    """Every fenced block: file, line, language, body, marker kind and value, claimed output."""
    found = []
    for path in paths or doc_files():
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        for m in FENCE.finditer(text):
            after = re.match(r"\s*It prints `([^`]*)`", text[m.end():m.end() + 300])
            found.append({"where": f"{os.path.relpath(path, ROOT)}:{text[:m.start()].count(chr(10)) + 1}",
                          "lang": m.group(3), "body": m.group(4), "marker": m.group(1),
                          "value": m.group(2), "prints": after.group(1) if after else None})
    return found


def shell_lines(body: str) -> list[str]:
    """The commands of a shell block: continuation lines joined, comments dropped."""
    joined = re.sub(r"\\\n\s*", " ", body)
    lines = [line.split(" #")[0].strip() for line in joined.splitlines()]
    return [line for line in lines if line and not line.startswith("#")]


def visadapt_commands(block: dict) -> list[list[str]]:
    """The ``visadapt`` argv (without the program) of every command of a shell block; raises
    ``ValueError`` naming a command that is not one."""
    out = []
    for line in shell_lines(block["body"]):
        for part in re.split(r"&&|;", line):
            words = shlex.split(part)
            if not words:
                continue
            if words[0] != ".venv/bin/visadapt":
                raise ValueError(f"{block['where']}: cannot run {part.strip()!r} (not a "
                                 "'.venv/bin/visadapt' command; mark the block <!-- needs: ... -->)")
            out.append(words[1:])
    return out


def check(block: dict) -> str:
    """What the test does with a block: "python", "shell", "skip"; raises ``ValueError`` for a
    block it cannot run and that is not marked."""
    if block["marker"] == "needs":
        if not block["value"].strip():
            raise ValueError(f"{block['where']}: <!-- needs: --> without a reason")
        return "skip"
    if block["marker"] == "run-by":
        return "run-by"
    if block["lang"] in NOT_CODE:
        return "skip"
    if block["lang"] == "python":
        return "python"
    if block["lang"] in SHELL:
        visadapt_commands(block)
        return "shell"
    raise ValueError(f"{block['where']}: a ```{block['lang']} block: give it a language "
                     f"(python, bash, or {', '.join(NOT_CODE)}) or a <!-- needs: ... --> marker")


ALL = blocks()


def _kind(block: dict) -> str:
    try:
        return check(block)
    except ValueError:
        return "unrunnable"  # test_every_block_is_runnable_or_marked names it


def test_every_block_is_runnable_or_marked():
    assert len(ALL) >= 10
    kinds = [check(b) for b in ALL]  # raises on a block that is neither
    assert kinds.count("python") >= 5 and kinds.count("shell") >= 3


def test_the_block_check_can_fail(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("```bash\nsudo make install\n```\n\n```\nno language\n```\n\n"
                    "<!-- needs: -->\n```python\nprint(1)\n```\n\n"
                    "<!-- needs: franka (an arm) -->\n```bash\nvisadapt servo --driver franky\n```\n")
    found = blocks([str(page)])
    for bad in found[:3]:
        with pytest.raises(ValueError):
            check(bad)
    assert check(found[3]) == "skip"


def test_run_by_blocks_are_in_their_script():
    marked = [b for b in ALL if b["marker"] == "run-by"]
    assert marked
    for block in marked:
        with open(os.path.join(ROOT, block["value"].strip()), encoding="utf-8") as fh:
            script = fh.read().splitlines()
        for line in block["body"].splitlines():
            command = line.split("   #")[0].rstrip()
            assert command in script, (block["where"], command)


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


def _commands():
    return [(b, argv) for b in ALL if _kind(b) == "shell" for argv in visadapt_commands(b)]


def test_shell_commands_parse_and_write_into_their_own_folders():
    from visadapt.cli.main import build_parser

    parser = build_parser()
    folders = []
    for _block, argv in _commands():
        args = parser.parse_args(argv)  # flags stay real: a renamed one fails here
        folders.append(_out_folder(args))
    folders = [f for f in folders if f is not None]
    assert len(folders) == len(set(folders)), folders


PYTHON = list({b["body"]: b for b in ALL if _kind(b) == "python"}.values())
RUNS = [(b, argv) for b, argv in _commands() if argv[0] in SIMULATING]


@pytest.mark.slow
@pytest.mark.parametrize("block", PYTHON, ids=[b["where"] for b in PYTHON])
def test_python_block_runs(block, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    exec(compile(block["body"], block["where"], "exec"), {"__name__": "__doc_block__"})
    if block["prints"] is not None:  # the page says what the block prints: it must
        assert block["prints"] in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("run", RUNS, ids=[f"{b['where']}:{argv[0]}" for b, argv in RUNS])
def test_simulating_shell_command_runs(run, tmp_path, monkeypatch):
    from visadapt.cli.main import main

    block, argv = run
    if "--plant" in argv:
        pytest.importorskip("mujoco")
    if "--vision" in argv:
        pytest.importorskip("cv2")
    for path in [a for a in argv if a.startswith(("examples/", "tests/data/"))]:  # clone-relative
        argv = [os.path.join(ROOT, a) if a == path else a for a in argv]
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    code = main([*argv, "--duration", "0.5", "--quiet", "--no-plots"])
    assert code in (0, 3, 4)  # it ran (a 0.5 s run may be judged degraded, never refused)
