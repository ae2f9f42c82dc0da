"""``truss-des report``: Fig. 9, learning curves, summary tables and the paper's claims from a stored sweep.

The command parses options and calls :func:`truss_des.report.write_report`; every decision lives in
:mod:`truss_des.report`. Exit codes: 2 for a selection or output directory that cannot be used, 3
for a database that cannot be read (missing, not ours, old schema).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from rich.markup import escape

from truss_des.cli.common import DEFAULT_DB, console, err_console, fail, parse_db, user_errors
from truss_des.cli.output import Format, jsonable, print_json
from truss_des.config import parse_override
from truss_des.errors import EXIT_USAGE

EPILOG = (
    "Examples:\n\n"
    "  truss-des report --db paper.db --out results/paper\n\n"
    "  truss-des report --db all.db --sweep 2 --out results/g025 --where learning.G=0.25\n\n"
    "  truss-des report --db paper.db --out results/tolerant --window 10 --tolerance 0.2"
    "   (convergence re-decided from the stored iterations)\n\n"
    "  truss-des report --db repro.db --out results/reproduction --study reproduction"
    "   (the factorial study of issue 12: claims per configuration of readings, effects, heat map)\n\n"
    "  truss-des report --db failsafe.db --out results/failsafe --study failsafe"
    "   (the fail-safe study of issue 15: recovery per method and fault mode)\n\n"
    "  truss-des report --db baselines.db --out results/baselines --study baselines"
    "   (methods (a)-(e) beside untrained play, Q-learning and the stored optimum: --preset baselines)\n\n"
    "Writes fig9.png/.svg, learning_curves.png/.svg, summary.csv/.md, claims.md/.csv and sweep.json; with "
    "--study reproduction README.md, configurations.csv, claims.csv, effects.csv, claims_map.png/.svg, configs/ "
    "and run.sh (docs/reproduction.md); with --study baselines fig9, learning_curves, summary.csv/.md, "
    "comparison.csv and README.md (docs/sweep.md, the baselines preset). The same database always gives the same bytes."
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
    study: Annotated[Optional[str], typer.Option(help="Write a study instead of Fig. 9: 'reproduction' (the factorial over readings; --window/--tolerance then set its tolerant criterion, default 10 and 0.2), 'failsafe' (recovery after an HOSV fails, --preset failsafe) or 'baselines' (Fig. 9 with untrained play, Q-learning and the optimum beside (a)-(e)).")] = None,
    format_: Annotated[Format, typer.Option("--format", "-f", help="How to print the summary: table, or json for scripts (files written, each claim's verdict).")] = Format.table,
) -> None:
    """Write the paper's Fig. 9, learning curves, per-method summary and the claims verdicts for a stored sweep."""
    from truss_des.report import ReportError, write_report
    from truss_des.report.claims import NOT_TESTED

    if curve_window < 1:
        raise fail(f"--curve-window must be at least 1 (got {curve_window})", EXIT_USAGE)
    if study == "baselines":
        _baselines(db, out, sweep, where, window, tolerance, curve_window, format_ == Format.json)
        return
    if study is not None:
        _study(db, out, study, sweep, where, window, tolerance, format_ == Format.json)
        return
    with user_errors():
        try:
            result = write_report(parse_db(db), out, sweep_id=sweep, where=_where(where), window=window,
                                  tolerance=tolerance, curve_window=curve_window)
        except ReportError as exc:
            raise fail(str(exc), EXIT_USAGE) from None
    if format_ == Format.json:
        print_json(report_data(result, out))
        return
    console.print(f"{len(result.selection.runs)} runs → {out}: " + ", ".join(p.name for p in result.files),
                  highlight=False)
    for claim in result.claims:
        why = f": {escape(claim.reason.removeprefix('not tested: '))}" if claim.verdict == NOT_TESTED else ""
        console.print(f"  claim {claim.number}: [bold]{claim.verdict}[/] — {escape(claim.claim)}{why}", highlight=False)


def report_data(result, out: Path) -> dict[str, Any]:
    """``report --format json``: where the files went and each claim's verdict, with its cells."""
    from truss_des.report.claims import missing_methods

    return {"out": str(out), "runs": len(result.selection.runs), "sweep_id": result.selection.sweep_id,
            "files": [p.name for p in result.files],
            "claims": [{"claim": c.number, "text": c.claim, "source": c.source, "verdict": c.verdict,
                        "holding": c.holding, "cells": len(c.cells), "reason": c.reason, "note": c.note,
                        "missing_methods": missing_methods(c.number, result.summary)}
                       for c in result.claims]}


report.__doc__ += "\n\n" + EPILOG


def _records(frame) -> list[dict[str, Any]]:
    """A summary table as JSON rows (NaN as null)."""
    return [jsonable(row) for row in frame.to_dict("records")]


def _baselines(db: str, out: Path, sweep: int | None, where: list[str] | None, window: int | None,
               tolerance: float | None, curve_window: int, as_json: bool = False) -> None:
    from truss_des.report import ReportError
    from truss_des.report.baselines import write_baselines

    if where or window is not None or tolerance is not None:
        raise fail("--where, --window and --tolerance do not apply to --study baselines: it reads every run of its "
                   "sweep with the stored convergence criterion", EXIT_USAGE)
    with user_errors():
        try:
            result = write_baselines(parse_db(db), out, sweep_id=sweep, curve_window=curve_window)
        except ReportError as exc:
            raise fail(str(exc), EXIT_USAGE) from None
    if as_json:
        print_json({"out": str(out), "runs": len(result.data.runs), "sweep_id": result.data.sweep_id,
                    "files": [p.name for p in result.files], "verdict": [line.removeprefix("* ") for line in result.verdict],
                    "summary": _records(result.summary), "comparison": _records(result.comparison)})
        return
    console.print(f"{len(result.data.runs)} runs → {out}: " + ", ".join(p.name for p in result.files), highlight=False)
    for line in result.verdict:
        console.print(f"  {line}", highlight=False)


def _study(db: str, out: Path, study: str, sweep: int | None, where: list[str] | None, window: int | None,
           tolerance: float | None, as_json: bool = False) -> None:
    from truss_des.report import ReportError
    from truss_des.report.study import write_study

    if where:
        raise fail("--where does not apply to --study: a study reads every run of its sweep", EXIT_USAGE)
    if study == "failsafe":
        _failsafe(db, out, sweep, window, tolerance, as_json)
        return
    with user_errors():
        try:
            result = write_study(db, out, study=study, sweep_id=sweep, window=window, tolerance=tolerance,
                                 progress=lambda text: (err_console if as_json else console).print(text, highlight=False))
        except ReportError as exc:
            raise fail(str(exc), EXIT_USAGE) from None
    data, claims = result.data, result.claims
    if as_json:
        print_json({"out": str(out), "runs": len(data.runs), "configurations": len(claims),
                    "readings": list(data.readings), "files": [p.name for p in result.files],
                    "claims": {criterion: {str(n): {verdict: int((claims[f"claim{n}_{criterion}"] == verdict).sum())
                                                    for verdict in claims[f"claim{n}_{criterion}"].unique()}
                                           for n in range(1, 5)} for criterion in ("strict", "tolerant")}})
        return
    console.print(f"{len(data.runs)} runs, {len(claims)} configurations of {len(data.readings)} readings → {out}: "
                  + ", ".join(p.name for p in result.files), highlight=False)
    for criterion in ("strict", "tolerant"):
        columns = [f"claim{n}_{criterion}" for n in range(1, 5)]
        every = int((claims[columns] == "reproduced").all(axis=1).sum())
        console.print(f"  {criterion}: {every} of {len(claims)} configurations reproduce all four claims; per claim: "
                      + ", ".join(f"{n}: " + ("not tested" if (claims[c] == "not tested").all()
                                              else str(int((claims[c] == "reproduced").sum())))
                                  for n, c in enumerate(columns, 1)),
                      highlight=False)


def _failsafe(db: str, out: Path, sweep: int | None, window: int | None, tolerance: float | None,
              as_json: bool = False) -> None:
    from truss_des.report import ReportError
    from truss_des.report.failsafe import write_failsafe
    from truss_des.report.study import _shown

    if window is not None or tolerance is not None:
        raise fail("--window/--tolerance do not apply to --study failsafe (its criteria are fixed: docs/sweep.md)",
                   EXIT_USAGE)
    with user_errors():
        try:
            result = write_failsafe(parse_db(db), out, sweep_id=sweep, shown=_shown(out))
        except ReportError as exc:
            raise fail(str(exc), EXIT_USAGE) from None
    if as_json:
        print_json({"out": str(out), "runs": len(result.runs), "sweep": result.sweep_name,
                    "files": [p.name for p in result.files], "verdict": result.verdict,
                    "summary": _records(result.summary)})
        return
    console.print(f"{len(result.runs)} runs → {out}: " + ", ".join(p.name for p in result.files), highlight=False)
    console.print(f"  the paper's fail-safe claim ((c)–(e) recover, (a), (b) do not): [bold]{result.verdict}[/]",
                  highlight=False)
