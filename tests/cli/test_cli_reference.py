"""The command line's help and its generated reference (cli/reference.py, issue 25 item 7):
README.md's command list, docs/cli.md and the option lists of the docs pages agree with the
parsers; every help text reads as printed; every documented command line parses; ``gimbal
--version`` gives the package's version."""

from __future__ import annotations

import re
import shlex
import tomllib
from pathlib import Path

import pytest

from cli.main import build_parser, main
from cli.reference import CLI_PAGE, cli_page, pages, refresh, subcommands, synopsis

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
RERUN = "stale: run `gimbal docs --only cli` and commit the result"


def all_parsers():
    parser = build_parser()
    return [parser, *subcommands(parser).values()]


def test_the_generated_pages_agree_with_the_parsers():
    assert (DOCS / CLI_PAGE).read_text(encoding="utf-8") == cli_page(DOCS), \
        f"docs/{CLI_PAGE} {RERUN}"
    found = pages(DOCS)
    assert ROOT / "README.md" in found and DOCS / "sweep.md" in found
    for page in found:
        text = page.read_text(encoding="utf-8")
        assert refresh(text, page, DOCS) == text, f"{page.relative_to(ROOT)} {RERUN}"


def test_the_readme_lists_every_command_and_the_version_option():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = text[text.index("<!-- gimbal docs: commands -->"):
                 text.index("<!-- end gimbal docs -->")]
    assert "`gimbal --version`" in block
    for name, parser in subcommands().items():
        assert f"`{synopsis(parser).split(' [options]')[0]}" in block.replace("\n  ", " "), name
        assert f"(docs/cli.md#gimbal-{name})" in block
    assert text.startswith("# Gimbal HILS FMU set\n\n```sh\nmake demo ")  # still first


def test_a_block_of_an_unknown_kind_is_refused():
    text = "<!-- gimbal docs: options nosuch -->\n<!-- end gimbal docs -->\n"
    with pytest.raises(ValueError, match="unknown generated block"):
        refresh(text, DOCS / "x.md", DOCS)


@pytest.mark.parametrize("parser", all_parsers(), ids=lambda p: p.prog)
def test_help_reads_as_written(parser, monkeypatch):
    """No doubled per cent sign (argparse fills an option's help with %-formatting but
    prints a description as it is: ``10 %%`` there stays ``10 %%``) and no unfilled
    ``%(...)s``, at any terminal width."""
    for columns in ("60", "200"):
        monkeypatch.setenv("COLUMNS", columns)
        text = parser.format_help()
        assert "%%" not in text and "%(" not in text, text


def test_what_the_stale_help_lacked():
    commands = subcommands()
    assert "10 % on J" in " ".join(commands["tune"].format_help().split())
    run_help = " ".join(commands["run"].format_help().split())
    assert "130 on Ctrl-C" in run_help
    export_help = " ".join(commands["export"].format_help().split())
    assert "tuning_file is exported as the gains it holds" in export_help
    assert "any other *_file parameter" in export_help


def test_version_is_the_package_metadata(capsys):
    expected = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    with pytest.raises(SystemExit) as stopped:
        main(["--version"])
    assert stopped.value.code == 0
    assert capsys.readouterr().out == f"gimbal {expected}\n"


def documented_command_lines():
    """Every ``gimbal`` command line in the ``sh`` blocks of README.md and docs/*.md."""
    found = []
    for page in [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]:
        for block in re.findall(r"^```sh\n(.*?)^```", page.read_text(encoding="utf-8"),
                                re.MULTILINE | re.DOTALL):
            for line in block.replace("\\\n", " ").splitlines():
                argv = shlex.split(line, comments=True)
                while argv and "=" in argv[0] and not argv[0].startswith("-"):
                    argv.pop(0)  # VAR=value before the command
                if argv and argv[-1] == "&":
                    argv.pop()
                if argv and Path(argv[0]).name == "gimbal":
                    found.append((page.name, argv[1:]))
    return found


@pytest.mark.parametrize("page, argv", documented_command_lines(),
                         ids=lambda x: " ".join(x) if isinstance(x, list) else x)
def test_every_documented_command_line_parses(page, argv):
    """A documented option that no parser has is a stale page."""
    parser = build_parser()
    try:
        parser.parse_args(argv)
    except SystemExit as exc:
        pytest.fail(f"{page}: gimbal {' '.join(argv)}: the parser refuses it ({exc.code})")


def test_gimbal_docs_only_cli_regenerates_the_pages(tmp_path, capsys):
    """What a developer who added an option runs: ``gimbal docs --only cli`` (no FMUs
    needed) fills emptied blocks of a README.md and a page beside --out, and writes
    cli.md, as the repository has them."""
    docs = tmp_path / "docs"
    docs.mkdir()
    empty = re.compile(r"(<!-- gimbal docs: [^>]*-->\n).*?(<!-- end gimbal docs -->)", re.S)
    for source, target in ((ROOT / "README.md", tmp_path / "README.md"),
                           (DOCS / "sweep.md", docs / "sweep.md")):
        target.write_text(empty.sub(r"\1\2", source.read_text(encoding="utf-8")))
    assert main(["docs", "--only", "cli", "--out", str(docs), "--fmus",
                 str(tmp_path / "none")]) == 0
    assert "wrote" in capsys.readouterr().out
    assert (tmp_path / "README.md").read_text() == (ROOT / "README.md").read_text()
    assert (docs / "sweep.md").read_text() == (DOCS / "sweep.md").read_text()
    assert (docs / CLI_PAGE).read_text() == (DOCS / CLI_PAGE).read_text()
    assert not (docs / "fmus.md").exists() and not (docs / "parameters.md").exists()
