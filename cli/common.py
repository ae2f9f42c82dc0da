"""What every command shares: turning known errors into a message and an exit code, no traceback."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator

import typer
from rich.console import Console
from rich.markup import escape

from truss_des.errors import EXIT_DATABASE, EXIT_INTERRUPTED, EXIT_USAGE, ConfigError, StoreError

console = Console()
err_console = Console(stderr=True)

DEFAULT_DB = "truss-des.db"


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
