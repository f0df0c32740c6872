"""Every `stridelab ...` command the README shows parses with the real command line (a command
that only reads well, like `admin create --username you`, would fail for whoever copies it)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from app.cli import build_parser

README = Path(__file__).resolve().parent.parent / "README.md"
INLINE = re.compile(r"`stridelab ([^`]+)`")


def _commands() -> list[str]:
    """The commands in the README's code blocks (continuation lines joined) and in its inline
    code spans; a span with placeholders (`...`, alternatives `a|b`) is prose, not a command."""
    out: list[str] = []
    fenced = False
    pending = ""
    for line in README.read_text().splitlines():
        if line.startswith("```"):
            fenced = not fenced
            continue
        if fenced:
            pending += line.rstrip("\\").strip() + " "
            if line.endswith("\\"):
                continue
            found = re.search(r"(?:^|\s)stridelab (.+)$", pending.strip())
            pending = ""
            if found:
                out.append(found.group(1).strip())
            continue
        out += [m.group(1).strip() for m in INLINE.finditer(line)]
    return [c for c in out if "..." not in c and "|" not in c and not re.search(r"[A-Z]{3,}", c)]


def test_the_readme_shows_commands() -> None:
    assert any(c.startswith("admin create") for c in _commands())


@pytest.mark.parametrize("command", _commands())
def test_each_readme_command_parses(command: str) -> None:
    words = [w for w in shlex.split(command) if not w.startswith("$")]
    try:
        build_parser().parse_args(words)
    except SystemExit as exc:
        pytest.fail(f"`stridelab {command}` does not parse (exit {exc.code})")
