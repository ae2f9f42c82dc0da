"""Click's usage errors in the project's words: one ``error: ...`` line, exit code 2, no boxed panel.

A bad option value (``--hosv five``), an unknown option or command and a missing option argument are
found by Click while it parses, before any command runs. Click (and Typer's rich panel) would print a
usage line, a hint and "Invalid value for '--hosv': Input should be a valid integer, unable to parse
string as an integer"; every other error of truss-des is one line ``error: WHAT (the fix)``
(``docs/errors.md``), so these are too: ``error: --hosv: must be a whole number (see truss-des run
--help)``.
"""

from __future__ import annotations

import contextlib
import re
from collections.abc import Iterator
from typing import Any

from typer.core import TyperGroup

try:  # Typer 0.2x parses with a Click of its own (typer._click), whose exceptions are not click's
    from typer._click import exceptions as click_errors
except ImportError:  # pragma: no cover - older Typer parses with the installed Click
    from click import exceptions as click_errors

from truss_des.cli.common import fail
from truss_des.errors import EXIT_USAGE

_PLAIN = (
    (re.compile(r"Input should be a valid integer.*"), "must be a whole number"),
    (re.compile(r"Input should be a valid number.*"), "must be a number"),
    (re.compile(r"Input should be"), "must be"),
    (re.compile(r"Value error, "), ""),
)


def plain(message: str) -> str:
    """A Click or Typer message without its parsers' wording (pydantic's "Input should be ...")."""
    for pattern, replacement in _PLAIN:
        message = pattern.sub(replacement, message)
    return message


def describe(error: Any) -> str:
    """The one line a usage error becomes: what was wrong, and where the help is."""
    text = error.format_message()
    found = re.match(r"^Invalid value for (.+?): (.*)$", text, re.S)
    if found:  # "--hosv: must be a whole number"
        text = f"{found.group(1).replace(chr(39), '')}: {found.group(2)}"
    text = plain(text).rstrip(".")
    ctx = getattr(error, "ctx", None)
    command = ctx.command_path if ctx is not None else "truss-des"
    return f"{text} (see {command} --help)"


@contextlib.contextmanager
def usage_errors() -> Iterator[None]:
    """Turn a Click usage error raised in the block into ``error: ...`` and exit code 2."""
    try:
        yield
    except click_errors.NoArgsIsHelpError:
        raise  # not an error: the help it shows is what the user asked for
    except click_errors.UsageError as exc:
        try:
            message = describe(exc)
        except Exception:  # noqa: BLE001 - a Click version whose messages look otherwise: its own words
            message = str(exc)
        raise fail(message, EXIT_USAGE) from None


class Group(TyperGroup):
    """The ``truss-des`` group (and ``truss-des db``): Click's parsing errors become ``error:`` lines."""

    def make_context(self, info_name: str | None, args: list[str], parent: Any = None,
                     **extra: Any) -> Any:
        with usage_errors():
            return super().make_context(info_name, args, parent=parent, **extra)

    def invoke(self, ctx: Any) -> Any:
        with usage_errors():
            return super().invoke(ctx)
