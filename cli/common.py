"""What every command shares: turning known errors into a message and an exit code, no traceback."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING

import typer
from rich.markup import escape

from truss_des.cli.output import OutputConsole
from truss_des.errors import EXIT_DATABASE, EXIT_INTERRUPTED, EXIT_USAGE, ConfigError, StoreError

if TYPE_CHECKING:  # pragma: no cover - the CLI starts without SQLAlchemy; parse_db imports it when needed
    from truss_des.db.database import Database

console = OutputConsole()  # not wrapped at 80 columns when not a terminal (truss_des/cli/output.py)
err_console = OutputConsole(stderr=True)

DEFAULT_DB = "truss-des.db"


def parse_db(text: str) -> Database:
    """``--db`` as the one value a command hands on (call it inside :func:`user_errors`: an empty or
    unparsable ``--db`` is a database error, exit code 3). Nothing is opened here."""
    from truss_des.db.database import Database

    return Database.of(text)


def fail(message: str, code: int) -> typer.Exit:
    # escape: messages quote user input and commands such as pip install 'truss-des[postgres]'
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    return typer.Exit(code)


@contextlib.contextmanager
def user_errors(interrupted: Callable[[], str] | None = None) -> Iterator[None]:
    """Map the library's user-facing errors to exit codes (2 usage/config, 3 database, 130 interrupted).

    ``interrupted`` says, after Ctrl-C or SIGTERM, what was stored and how to go on (the command knows)."""
    try:
        yield
    except ConfigError as exc:
        raise fail(str(exc), EXIT_USAGE) from None
    except StoreError as exc:
        raise fail(str(exc), EXIT_DATABASE) from None
    except KeyboardInterrupt:
        message = "interrupted"
        if interrupted is not None:
            with contextlib.suppress(Exception):  # best effort: nothing may mask the interruption
                message = f"interrupted: {interrupted()}"
        err_console.print(escape(message), style="yellow", highlight=False, soft_wrap=True)
        sys.stderr.flush()
        raise typer.Exit(EXIT_INTERRUPTED) from None
