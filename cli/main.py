"""``truss-des``: the command-line entry point. Each command lives in its own module and is
registered here; a command parses its options, calls one library function and prints."""

from __future__ import annotations

import typer

from truss_des.cli import audit as audit_command
from truss_des.cli import db as db_command
from truss_des.cli import optimum as optimum_command
from truss_des.cli import query as query_command
from truss_des.cli import report as report_command
from truss_des.cli import run as run_command
from truss_des.cli import sweep as sweep_command

app = typer.Typer(
    name="truss-des",
    help="Space robots (HOSVs) that learn to build a truss without communication: run, sweep, store, query, audit.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", help="Print the package version and exit.", is_eager=True),
) -> None:
    """Space robots (HOSVs) that learn to build a truss without communication."""
    if version:
        from importlib.metadata import version as installed

        typer.echo(f"truss-des {installed('truss-des')}")
        raise typer.Exit()


app.command("run")(run_command.run)
app.command("query", cls=query_command.QueryCommand)(query_command.query)
app.add_typer(db_command.app, name="db")
app.command("sweep")(sweep_command.sweep)
app.command("audit")(audit_command.audit)
app.command("report")(report_command.report)
app.command("optimum")(optimum_command.optimum)


def main() -> None:  # pragma: no cover - console entry
    app()
