"""What every command shares: turning known errors into a message and an exit code, no traceback."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from typing import TYPE_CHECKING

import typer
from rich.console import Console
from rich.markup import escape

from truss_des.errors import EXIT_DATABASE, EXIT_INTERRUPTED, EXIT_USAGE, ConfigError, StoreError

if TYPE_CHECKING:  # pragma: no cover - the CLI starts without SQLAlchemy; parse_db imports it when needed
    from truss_des.db.database import Database

console = Console()
err_console = Console(stderr=True)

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
def user_errors() -> Iterator[None]:
    """Map the library's user-facing errors to exit codes (2 usage/config, 3 database, 130 interrupted)."""
    try:
        yield
    except ConfigError as exc:
        raise fail(str(exc), EXIT_USAGE) from None
    except StoreError as exc:
        raise fail(str(exc), EXIT_DATABASE) from None
    except KeyboardInterrupt:
        err_console.print("interrupted", style="yellow")
        sys.stderr.flush()
        raise typer.Exit(EXIT_INTERRUPTED) from None
