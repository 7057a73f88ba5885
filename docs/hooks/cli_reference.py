"""MkDocs hook: the CLI reference page (docs/cli.md) is generated from the parser at build time.

``docs/cli.md`` holds the marker ``<!-- cli-reference -->``; this hook replaces it with one
section per ``visadapt`` sub-command (its description and a table of its options: flags,
default, help), read from ``visadapt.cli.main.build_parser()``. Nothing is hand-copied, so the
page cannot drift from the flags the command accepts.
"""

from __future__ import annotations

import argparse

MARKER = "<!-- cli-reference -->"


def _cell(text) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _options_table(parser: argparse.ArgumentParser) -> list[str]:
    rows = ["| option | default | what |", "|---|---|---|"]
    for action in parser._actions:  # argparse's own list of the parser's arguments
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        if action.help == argparse.SUPPRESS:
            continue
        names = ", ".join(f"`{n}`" for n in action.option_strings) or f"`{action.dest}`"
        if action.option_strings and action.nargs != 0 and action.metavar:
            names += f" `{_cell(action.metavar)}`"
        elif action.choices and action.nargs != 0:
            names += " `{" + ",".join(map(str, action.choices)) + "}`"
        default = action.default
        shown = "" if default in (None, False, argparse.SUPPRESS) else f"`{_cell(default)}`"
        help_text = (action.help or "") % {"default": default, "prog": parser.prog} \
            if action.help and "%(" in action.help else (action.help or "")
        rows.append(f"| {names} | {shown} | {_cell(help_text)} |")
    return rows


def cli_markdown() -> str:
    """The generated reference: the top-level command, then each sub-command."""
    from visadapt.cli.main import build_parser

    parser = build_parser()
    out = [f"```text\n{parser.format_usage().strip()}\n```", ""]
    if parser.description:
        out += [_cell(parser.description), ""]
    if parser.epilog:
        out += ["```text", parser.epilog.strip(), "```", ""]
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    helps = {c.dest: c.help for a in subs for c in a._choices_actions}
    for action in subs:
        for name, sub in action.choices.items():
            out += [f"## visadapt {name}", ""]
            summary = sub.description or helps.get(name) or ""
            if summary:
                out += [_cell(summary), ""]
            out += [f"```text\n{sub.format_usage().strip()}\n```", ""]
            out += _options_table(sub) + [""]
    return "\n".join(out)


def on_page_markdown(markdown: str, page, config, files) -> str:  # noqa: ARG001 (MkDocs hook)
    if MARKER in markdown:
        return markdown.replace(MARKER, cli_markdown())
    return markdown
