"""``truss-des``: the command-line entry point. Each command lives in its own module and is
registered here; a command parses its options, calls one library function and prints."""

from __future__ import annotations

import typer

from truss_des.cli import audit as audit_command
from truss_des.cli import db as db_command
from truss_des.cli import optimum as optimum_command
from truss_des.cli import query as query_command
from truss_des.cli import replay as replay_command
from truss_des.cli import report as report_command
from truss_des.cli import run as run_command
from truss_des.cli import runs as runs_command
from truss_des.cli import sweep as sweep_command
from truss_des.cli.usage import Group
from truss_des.cli import ui as ui_command

app = typer.Typer(
    name="truss-des",
    cls=Group,  # Click's usage errors as one `error:` line (truss_des/cli/usage.py)
    help="Space robots (HOSVs) that learn to build a truss without communication: run, sweep, store, query, audit.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _print_version(value: bool) -> None:
    """``--version``: eager, so it answers before Click asks for a command (as ``--help`` does)."""
    if value:
        from truss_des import __version__

        typer.echo(f"truss-des {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", help="Print the package version and exit.", is_eager=True,
                                 callback=_print_version),
) -> None:
    """Space robots (HOSVs) that learn to build a truss without communication."""


app.command("run")(run_command.run)
app.command("query", cls=query_command.QueryCommand)(query_command.query)
app.add_typer(db_command.app, name="db")
app.command("sweep")(sweep_command.sweep)
app.command("audit")(audit_command.audit)
app.command("replay")(replay_command.replay)
app.command("report")(report_command.report)
app.command("runs")(runs_command.runs)
app.command("ui")(ui_command.ui)
app.command("optimum")(optimum_command.optimum)


def main() -> None:  # pragma: no cover - console entry
    app()
