"""``truss-des report``: Fig. 9, learning curves, summary tables and the paper's claims from a stored sweep.

The command parses options and calls :func:`truss_des.report.write_report`; every decision lives in
:mod:`truss_des.report`. Exit codes: 2 for a selection or output directory that cannot be used, 3
for a database that cannot be read (missing, not ours, old schema).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from truss_des.cli.common import DEFAULT_DB, console, fail, parse_db, user_errors
from truss_des.config import parse_override
from truss_des.errors import EXIT_USAGE

EPILOG = (
    "Examples:\n\n"
    "  truss-des report --db paper.db --out results/paper\n\n"
    "  truss-des report --db all.db --sweep 2 --out results/g025 --where learning.G=0.25\n\n"
    "  truss-des report --db paper.db --out results/tolerant --window 10 --tolerance 0.2"
    "   (convergence re-decided from the stored iterations)\n\n"
    "Writes fig9.png/.svg, learning_curves.png/.svg, summary.csv/.md, claims.md/.csv and sweep.json; "
    "the same database always gives the same bytes."
)


def _where(items: list[str] | None) -> dict[str, Any]:
    where: dict[str, Any] = {}
    for text in items or []:
        path, value = parse_override(text)
        where[".".join(path)] = value
    return where


def report(
    db: Annotated[str, typer.Option(help="SQLite file or SQLAlchemy URL holding the sweep.")] = DEFAULT_DB,
    out: Annotated[Path, typer.Option(help="Directory to write the figures and tables into (created if needed).")] = Path("report"),
    sweep: Annotated[Optional[int], typer.Option("--sweep", help="Sweep id, when the database holds several.")] = None,
    where: Annotated[Optional[list[str]], typer.Option("--where", "-w", help="Keep runs whose configuration field has this value, e.g. learning.G=0.25 (repeatable).")] = None,
    window: Annotated[Optional[int], typer.Option(help="Re-decide convergence post hoc: consecutive completed iterations. [default: as stored]")] = None,
    tolerance: Annotated[Optional[float], typer.Option(help="Re-decide convergence post hoc: relative spread of steps allowed. [default: as stored]")] = None,
    curve_window: Annotated[int, typer.Option(help="Moving-average window of the learning curves, in iterations.")] = 25,
) -> None:
    """Write the paper's Fig. 9, learning curves, per-method summary and the claims verdicts for a stored sweep."""
    from truss_des.report import ReportError, write_report

    if curve_window < 1:
        raise fail(f"--curve-window must be at least 1 (got {curve_window})", EXIT_USAGE)
    with user_errors():
        try:
            result = write_report(parse_db(db), out, sweep_id=sweep, where=_where(where), window=window,
                                  tolerance=tolerance, curve_window=curve_window)
        except ReportError as exc:
            raise fail(str(exc), EXIT_USAGE) from None
    console.print(f"{len(result.selection.runs)} runs → {out}: " + ", ".join(p.name for p in result.files),
                  highlight=False)
    for claim in result.claims:
        console.print(f"  claim {claim.number}: [bold]{claim.verdict}[/] — {claim.claim}", highlight=False)


report.__doc__ += "\n\n" + EPILOG
