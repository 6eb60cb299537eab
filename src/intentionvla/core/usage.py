"""Usage errors as one line: `error: PROG: what was wrong (see 'PROG --help')`.

Two parsers produce them: the argparse dispatcher (`OneLineParser`, whose sub-commands
inherit the class) and the CLIs generated from typed configs (tyro, which draws a boxed
message: `parse_quietly` captures it and says it in one line). Both exit with status 2,
as argparse does.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import re
import sys
from collections.abc import Callable
from typing import NoReturn, TypeVar

T = TypeVar("T")
_FRAME = "╭╮╰╯│┃|"
_RULE = "─━-= "
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def usage_error(prog: str, problem: str) -> NoReturn:
    """Print the one-line usage error and leave with status 2."""
    problem = " ".join(problem.split()).rstrip(".")
    print(f"error: {prog}: {problem} (see '{prog} --help')", file=sys.stderr)
    raise SystemExit(2)


class OneLineParser(argparse.ArgumentParser):
    """argparse, with a usage error in one `error:` line instead of the usage block."""

    def error(self, message: str) -> NoReturn:
        usage_error(self.prog, message)


def box_text(text: str) -> str:
    """The problem a boxed message states: the rows between its title (the first line) and
    its first rule, without the frame ("Unrecognized options: --bogus, 1"). tyro draws the
    box in Unicode or, when stdout is not UTF-8, in ASCII (a title, then rules of '-')."""
    lines = [line for line in _ANSI.sub("", text).splitlines() if line.strip()]
    rows: list[str] = []
    for line in lines[1:]:  # the first is the title
        inner = line.strip().strip(_FRAME).strip()
        if not inner.strip(_RULE):  # a rule: what follows is help, not the problem
            if rows:
                break
            continue
        rows.append(inner)
    return " ".join(" ".join(rows).split()) or " ".join(_ANSI.sub("", text).split())


def parse_quietly(parse: Callable[[], T], prog: str) -> T:
    """Run a generated CLI's `parse()`; its boxed usage error becomes one line (exit 2).
    Help (exit 0) and anything else it prints pass through unchanged."""
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            return parse()
    except SystemExit as exc:
        text, captured = captured.getvalue(), None
        if exc.code == 2 and text.strip():
            usage_error(prog, box_text(text).replace(f"Missing from {prog}:", "missing"))
        sys.stderr.write(text)
        raise
    finally:
        if captured is not None:
            sys.stderr.write(captured.getvalue())
