"""``truss-des ui``: serve the read-only web dashboard (:mod:`truss_des.ui`) over one database.

Thin: check the options, show the database can be read (before anything listens), bind the port,
print the address, serve until Ctrl-C. The web stack is the optional extra ``[ui]``; without it the
command says how to install it (exit 2) and the rest of the CLI is unaffected.
"""

from __future__ import annotations

import importlib.util
from typing import Annotated

import typer

from truss_des.cli.common import DEFAULT_DB, console, err_console, fail, parse_db, user_errors
from truss_des.errors import EXIT_USAGE

UI_EXTRA = "pip install 'truss-des[ui]'"
NEEDED = ("starlette", "uvicorn", "jinja2", "plotly")


def ui(
    db: Annotated[str, typer.Option(help="SQLite file or SQLAlchemy URL of the database (opened read-only).")] = DEFAULT_DB,
    host: Annotated[str, typer.Option(help="Address to listen on; the default answers only this machine.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port to listen on; 0 picks a free one.", min=0, max=65535)] = 0,
) -> None:
    """Browse the database in a web browser: runs, learning curves, audits, Fig. 9, SQL. Read-only.

    Prints the address to open; Ctrl-C stops it. Needs the extra: pip install 'truss-des[ui]'.

    Examples:

      truss-des ui --db paper.db

      truss-des ui --db postgresql://postgres@127.0.0.1/test --port 8050
    """
    missing = [name for name in NEEDED if importlib.util.find_spec(name) is None]
    if missing:
        raise fail(f"truss-des ui needs {', '.join(missing)}: {UI_EXTRA}", EXIT_USAGE)
    if not host.strip():
        raise fail("--host is empty: give an address to listen on, e.g. 127.0.0.1", EXIT_USAGE)
    from truss_des.ui.app import address, bind, check_database, is_loopback, serve

    with user_errors():
        database = check_database(parse_db(db))
    try:
        sock = bind(host, port)
    except OSError as exc:
        raise fail(f"cannot listen on {host}:{port}: {exc.strerror or exc}"
                   + (" (choose another --port, or 0 for a free one)" if port else ""), EXIT_USAGE) from None
    if not is_loopback(host):
        err_console.print(f"warning: listening on {host}: other machines can read this database "
                          "(the dashboard has no login)", style="yellow", highlight=False)
    console.print(f"truss-des ui: {database.label} (read-only) at {address(sock)}", highlight=False, soft_wrap=True)
    console.print("press Ctrl-C to stop", style="dim", highlight=False)
    console.file.flush()
    with user_errors():
        serve(database, sock, host=host)
    console.print("stopped", style="dim", highlight=False)
