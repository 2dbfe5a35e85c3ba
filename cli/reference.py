"""The command line's reference, generated from its parsers (``gimbal docs``).

The argparse parsers of :mod:`cli` are the one place for the options and their help:
README.md's list of commands, ``docs/cli.md`` (every command's usage, description and
options) and the option lists of the docs pages are made from them. A page holds a
generated block between two comments::

    <!-- gimbal docs: commands -->        every command, its usage and description
    <!-- gimbal docs: options sweep -->   the options of ``gimbal sweep``
    ...
    <!-- end gimbal docs -->

``gimbal docs`` (``--only cli`` for this part alone) rewrites every block of README.md and
``docs/*.md`` and writes ``docs/cli.md``; tests/cli/test_cli_reference.py fails when one is
stale. A new option or command needs no edit of any page: rerun the generator.
"""

from __future__ import annotations

import argparse
import os
import re
import textwrap
from pathlib import Path

#: the generated reference page, in the docs folder
CLI_PAGE = "cli.md"
BLOCK = re.compile(r"(?P<head><!-- gimbal docs: (?P<kind>[a-z]+)(?: (?P<name>[a-z]+))? -->\n)"
                   r"(?P<body>.*?)(?P<tail><!-- end gimbal docs -->)", re.DOTALL)
#: a mention of a docs page in a help text, linked in the generated Markdown
DOC_MENTION = re.compile(r"\bdocs/([a-z_]+\.md)\b")
WIDTH = 92  # characters per line of the generated Markdown (and of docs/cli.md's usage)


def main_parser() -> argparse.ArgumentParser:
    from cli.main import build_parser

    return build_parser()


def subcommands(parser: argparse.ArgumentParser | None = None
                ) -> dict[str, argparse.ArgumentParser]:
    """Every subcommand's parser, by name, in the order ``gimbal --help`` lists them."""
    parser = parser or main_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _formatter(parser: argparse.ArgumentParser) -> argparse.HelpFormatter:
    # argparse's own formatting of an action's help and invocation (private methods, as
    # stable as argparse; reused so that the docs read exactly as --help does)
    return argparse.HelpFormatter(parser.prog, width=10**6)


def help_text(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """An option's help as ``--help`` prints it (``%(default)s`` filled, ``%%`` as %)."""
    return _formatter(parser)._expand_help(action) if action.help else ""


def description(parser: argparse.ArgumentParser) -> str:
    """A command's description as ``--help`` prints it (argparse fills only ``%(prog)s``
    in a description: a literal per cent sign is written once)."""
    text = parser.description or ""
    return text % {"prog": parser.prog} if "%(prog)" in text else text


def invocation(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """``--vary COMP.VAR=SPEC``, ``SCENARIO [SCENARIO ...]``..."""
    formatter = _formatter(parser)
    if action.option_strings:
        return formatter._format_action_invocation(action)
    return formatter._format_args(action, action.dest)


def usage(parser: argparse.ArgumentParser) -> str:
    """The usage, as ``--help`` prints it at :data:`WIDTH` characters (whatever the
    terminal's width), without ``[-h]``."""
    formatter = argparse.HelpFormatter(parser.prog, width=WIDTH)
    formatter.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups,
                        prefix="")
    return formatter.format_help().strip("\n").replace(" [-h]", "")


def bullet(text: str) -> str:
    """A Markdown list item, wrapped at :data:`WIDTH`."""
    return textwrap.fill(text, WIDTH, initial_indent="- ", subsequent_indent="  ",
                         break_long_words=False, break_on_hyphens=False)


def synopsis(parser: argparse.ArgumentParser) -> str:
    """``gimbal sweep SCENARIO [SCENARIO ...] --out OUT [options]``: the arguments and
    the required options, the others as ``[options]``."""
    parts = [parser.prog]
    optional = False
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        if not action.option_strings:
            parts.append(invocation(parser, action))
        elif action.required:
            parts.append(f"{action.option_strings[-1]} "
                         f"{_formatter(parser)._format_args(action, action.dest.upper())}")
        else:
            optional = True
    return " ".join(parts + (["[options]"] if optional else []))


def linked(text: str, page: Path, docs: Path) -> str:
    """``text`` with each ``docs/X.md`` a Markdown link, relative to ``page``."""
    def link(match: re.Match) -> str:
        target = os.path.relpath(docs / match.group(1), page.parent)
        return f"[{match.group(0)}]({Path(target).as_posix()})"

    return DOC_MENTION.sub(link, text)


def anchor(parser: argparse.ArgumentParser) -> str:
    """The anchor of a command's section in docs/cli.md (``gimbal-sweep``)."""
    return parser.prog.replace(" ", "-")


def option_list(parser: argparse.ArgumentParser, page: Path, docs: Path) -> str:
    """Markdown bullets of a command's arguments and options, by argument group."""
    lines = []
    for group in parser._action_groups:
        actions = [a for a in group._group_actions if not isinstance(
            a, argparse._HelpAction | argparse._SubParsersAction)]
        if not actions:
            continue
        if group.title not in ("positional arguments", "options", "optional arguments"):
            lines.append(f"*{group.title}:*")
            lines.append("")
        for action in actions:
            required = action.required and bool(action.option_strings)
            text = help_text(parser, action)
            lines.append(bullet(f"`{invocation(parser, action)}`"
                                + (" (required)" if required else "")
                                + (f": {linked(text, page, docs)}" if text else "")))
        lines.append("")
    return "\n".join(lines).rstrip("\n") + "\n"


def command_list(page: Path, docs: Path, parser: argparse.ArgumentParser | None = None
                 ) -> str:
    """README.md's list: the top-level options, then every command with its synopsis, its
    description and a link to its options in docs/cli.md."""
    parser = parser or main_parser()
    reference = Path(os.path.relpath(docs / CLI_PAGE, page.parent)).as_posix()
    lines = []
    for action in parser._actions:
        if action.option_strings and not isinstance(action, argparse._HelpAction):
            lines.append(bullet(f"`{parser.prog} {invocation(parser, action)}`: "
                                f"{help_text(parser, action)}"))
    for sub in subcommands(parser).values():
        lines.append(bullet(f"`{synopsis(sub)}`: {linked(description(sub), page, docs)} "
                            f"([options]({reference}#{anchor(sub)}))"))
    return "\n".join(lines) + "\n"


def cli_page(docs: Path) -> str:
    """docs/cli.md: every command's usage, description and options."""
    page = docs / CLI_PAGE
    parser = main_parser()
    parts = ["# The `gimbal` command", "",
             textwrap.fill("Generated by `gimbal docs` (`--only cli`) from the command's "
                           "argparse parsers (`cli/*.py`), which `gimbal COMMAND --help` "
                           "prints too; edit those, not this page.", WIDTH),
             "", "```", usage(parser), "```", "",
             option_list(parser, page, docs).rstrip("\n"), ""]
    for sub in subcommands(parser).values():
        parts += [f"## {sub.prog}", "", "```", usage(sub), "```", "",
                  textwrap.fill(linked(description(sub), page, docs), WIDTH,
                                break_long_words=False, break_on_hyphens=False), "",
                  option_list(sub, page, docs).rstrip("\n"), ""]
    return "\n".join(parts)


def refresh(text: str, page: Path, docs: Path) -> str:
    """``text`` (the content of ``page``) with every generated block rewritten.

    Raises
    ------
    ValueError
        A block of an unknown kind, or the options of an unknown command.
    """
    commands = subcommands()

    def body(match: re.Match) -> str:
        kind, name = match.group("kind"), match.group("name")
        if kind == "commands" and name is None:
            new = command_list(page, docs)
        elif kind == "options" and name in commands:
            new = option_list(commands[name], page, docs)
        else:
            raise ValueError(f"{page}: unknown generated block {match.group('head').strip()} "
                             f"(expected 'commands' or 'options' and one of "
                             f"{', '.join(commands)})")
        return match.group("head") + new + match.group("tail")

    return BLOCK.sub(body, text)


def pages(docs: Path) -> list[Path]:
    """The pages whose generated blocks ``gimbal docs`` keeps: ``docs/*.md`` and the
    README.md beside the docs folder."""
    return sorted(p for p in [*docs.glob("*.md"), docs.parent / "README.md"]
                  if p.is_file() and BLOCK.search(p.read_text(encoding="utf-8")))


def write_reference(docs: Path) -> list[Path]:
    """Write docs/cli.md and refresh every page's blocks; returns the files changed or
    written."""
    contents = {docs / CLI_PAGE: cli_page(docs)}
    for page in pages(docs):  # all made before any is written (a bad block: none is)
        text = page.read_text(encoding="utf-8")
        if (new := refresh(text, page, docs)) != text:
            contents[page] = new
    for path, text in contents.items():
        path.write_text(text, encoding="utf-8")
    return list(contents)
