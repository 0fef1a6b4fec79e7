"""The README is the front door: short, its quick start first, its commands real, its links alive."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
CI_RUN = REPO / ".ci" / "run"

MAX_LINES = 200
QUICK_START_LINES = 30
INSTALL_AND_RUN = "pip install -e . && python -m hsim run scenes/nut_assembly.xml"

_FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", re.M | re.S)
_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def _text() -> str:
    return README.read_text(encoding="utf-8")


def _ci_test_command() -> str:
    lines = [ln.strip() for ln in CI_RUN.read_text(encoding="utf-8").splitlines()]
    commands = [ln for ln in lines if ln and not ln.startswith("#") and "pytest" in ln]
    assert len(commands) == 1, f"{CI_RUN}: expected one pytest command line, found {commands}"
    return commands[0]


def _code_blocks(text: str) -> list[str]:
    return _FENCE.findall(text)


_COMMAND_START = re.compile(r"(?:^|&&|\|\||;|\|)\s*(?:python\s+-m\s+hsim|hsim)\s")


def _shell_words(line: str) -> list[str]:
    """A shell line's words, with ``&&``, ``||``, ``;`` and ``|`` as words of their own, comments dropped."""
    lexer = shlex.shlex(line, posix=True, punctuation_chars=";&|")
    lexer.whitespace_split = True
    return list(lexer)


def _hsim_commands(text: str) -> list[list[str]]:
    """The argv after the program name of every ``python -m hsim ...`` / ``hsim ...`` in a code block."""
    found = []
    for block in _code_blocks(text):
        for line in block.splitlines():
            if not _COMMAND_START.search(line.split("#", 1)[0] + " "):
                continue
            command: list[str] = []
            for word in _shell_words(line) + [";"]:
                if word in ("&&", "||", ";", "|"):
                    if command[:3] == ["python", "-m", "hsim"]:
                        found.append(command[3:])
                    elif command[:1] == ["hsim"]:
                        found.append(command[1:])
                    command = []
                else:
                    command.append(word)
    return found


def test_readme_is_short_and_starts_with_the_quick_start() -> None:
    lines = _text().splitlines()
    assert len(lines) <= MAX_LINES, f"README.md has {len(lines)} lines; at most {MAX_LINES} (move detail to docs/)"
    head = "\n".join(lines[:QUICK_START_LINES])
    for command in (INSTALL_AND_RUN, _ci_test_command()):
        assert command in head, f"{command!r} is not within README.md's first {QUICK_START_LINES} lines"


def test_readme_test_command_is_the_one_ci_runs() -> None:
    ci = _ci_test_command()
    assert ci == 'pip install -e ".[test]" && pytest'
    quoted = [ln.strip() for block in _code_blocks(_text()) for ln in block.splitlines() if "pytest" in ln]
    assert quoted, "README.md quotes no test command"
    assert quoted[0] == ci, f"README.md's test command {quoted[0]!r} differs from .ci/run's {ci!r}"


@pytest.fixture(scope="module")
def parser():
    from hsim.cli import build_parser

    return build_parser()


def test_readme_quotes_hsim_commands(parser) -> None:
    commands = _hsim_commands(_text())
    verbs = {argv[0] for argv in commands if argv}
    assert {"run", "collect", "train", "inspect", "report", "robustness"} <= verbs, verbs


def _verb_flags(parser, verb: str) -> set[str]:
    """Every option string of ``verb``'s sub-parser (argparse would also take an abbreviation)."""
    subparsers = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return set(subparsers.choices[verb]._option_string_actions)


def _refused(parser, argv: list[str]) -> str | None:
    """Why the CLI refuses ``argv`` (None: it parses). Runs nothing: files need not exist."""
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: an unknown verb or flag, a missing or malformed value
        return f"argparse exit {exc.code}"
    flags = {w.split("=", 1)[0] for w in argv[1:] if w.startswith("--")}
    unknown = flags - _verb_flags(parser, args.command)
    return f"not the full name of a flag: {sorted(unknown)}" if unknown else None


def _check_commands(parser, path: Path, capsys) -> None:
    bad = [f"hsim {shlex.join(argv)}: {why}" for argv in _hsim_commands(path.read_text(encoding="utf-8"))
           for why in [_refused(parser, argv)] if why]
    capsys.readouterr()  # argparse's own messages
    assert not bad, f"{path.relative_to(REPO)}: commands the CLI refuses:\n" + "\n".join(bad)


def test_every_hsim_command_in_the_readme_parses(parser, capsys) -> None:
    _check_commands(parser, README, capsys)


@pytest.mark.parametrize("page", sorted([*(REPO / "docs").glob("*.md"), *(REPO / "docs" / "tasks").glob("*.md")]),
                         ids=lambda p: str(p.relative_to(REPO / "docs")))
def test_every_hsim_command_in_a_docs_page_parses(parser, page, capsys) -> None:
    _check_commands(parser, page, capsys)


@pytest.mark.parametrize("argv", [["nonsense", "scenes/nut_assembly.xml"],
                                  ["run", "scenes/nut_assembly.xml", "--no-such-flag"],
                                  ["train", "scenes/nut_assembly.xml", "--episodes", "3"]])
def test_the_check_refuses_an_unknown_verb_or_flag(parser, argv, capsys) -> None:
    assert _refused(parser, argv) == "argparse exit 2"


def test_the_check_refuses_an_abbreviated_flag(parser) -> None:
    assert _refused(parser, ["run", "scenes/nut_assembly.xml", "--episodes", "3"]) is None
    assert "--epis" in _refused(parser, ["run", "scenes/nut_assembly.xml", "--epis", "3"])


def test_command_extraction_reads_every_form() -> None:
    text = ("```bash\npip install -e . && python -m hsim run scenes/x.xml   # a comment\n"
            "hsim inspect runs/latest --json\n# python -m hsim nope\n```\nhsim report outside a block\n")
    assert _hsim_commands(text) == [["run", "scenes/x.xml"], ["inspect", "runs/latest", "--json"]]


def _relative_links(path: Path) -> list[str]:
    links = []
    for target in _LINK.findall(path.read_text(encoding="utf-8")):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I) or target.startswith("#"):
            continue  # a URL (http:, mailto:) or an anchor on the same page
        links.append(target.split("#", 1)[0])
    return links


def test_every_relative_link_in_the_readme_exists() -> None:
    links = _relative_links(README)
    assert links, "README.md links to nothing"
    missing = [t for t in links if not (README.parent / t).exists()]
    assert not missing, f"README.md links to missing files: {missing}"


def test_every_relative_link_in_the_docs_pages_exists() -> None:
    pages = [p for p in (REPO / "docs").rglob("*.md")]
    missing = [f"{p.relative_to(REPO)}: {t}" for p in pages for t in _relative_links(p) if not (p.parent / t).exists()]
    assert not missing, "links to missing files:\n" + "\n".join(missing)


def test_every_figure_in_the_readme_links_to_the_page_that_reproduces_it() -> None:
    text = _text()
    for m in re.finditer(r"!\[[^\]]*\]\(([^)\s]+)\)", text):
        after = text[m.end():m.end() + 600]
        pages = [t for t in _LINK.findall(after) if t.startswith("docs/") and t.endswith(".md")]
        assert pages, f"figure {m.group(1)} has no link to the docs page that reproduces it"
