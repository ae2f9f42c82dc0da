"""``truss-des replay``: store the fired rules a run was stored without, recomputed from its configuration and seed.

Thin on purpose: parse, call :func:`truss_des.replay.replay_run`, show progress and print what was done.
A request the database cannot answer (no such run, a range outside its iterations, a malformed range, a
run still ``running``) is exit code 2; a run that does not replay here (another model revision or package
version, a changed row) or a database that cannot be read or written is exit code 3 — nothing written.
"""

from __future__ import annotations

from typing import Annotated, Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from truss_des.cli.common import DEFAULT_DB, console, parse_db, user_errors
from truss_des.stopping import Stopper


def replay(
    run: Annotated[int, typer.Option("--run", "-r", help="Run id (runs.id) to replay.")],
    iterations: Annotated[Optional[str], typer.Option(
        "--iterations", "-i", help="Which iterations: A-B (e.g. 1-100) or one, N; default: all the run's.")] = None,
    db: Annotated[str, typer.Option(help="SQLite file or SQLAlchemy URL of the database holding the run.")] = DEFAULT_DB,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar; print only what was done.")] = False,
) -> None:
    """Store the fired-rule rows of a run stored with --trace iterations or outcomes, exactly as --trace full
    would have: the run is simulated again from its stored configuration and seed (up to the last iteration
    asked for), every simulated iteration checked against the stored one first; iterations whose fired rules
    are stored already are skipped. All or nothing: one transaction.

    Examples:

      truss-des replay --db study.db --run 12

      truss-des replay --db study.db --run 12 --iterations 30-40

      truss-des replay --db postgresql://user@host/runs --run 7 --iterations 37
    """
    from truss_des.replay import parse_iterations, replay_run

    with user_errors(), Stopper() as stops:  # Ctrl-C / SIGTERM: exit 130, the transaction rolled back
        wanted = parse_iterations(iterations)
        database = parse_db(db)
        columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()]
        with Progress(*columns, console=console, disable=quiet, transient=True) as bar:
            tasks: dict[str, int] = {}

            def progress(phase: str, done: int, total: int) -> None:
                if phase not in tasks:
                    tasks[phase] = bar.add_task(f"run {run}: {phase}", total=total)
                bar.update(tasks[phase], completed=done)

            result = replay_run(database, run, wanted, progress=progress, stop=stops)
    span = f"iterations {result.first}–{result.last}" if result.first != result.last else f"iteration {result.first}"
    if result.skipped:
        console.print(f"skipped {_numbers(result.skipped)}: their fired rules are stored already", highlight=False)
    if not result.replayed:
        console.print(f"run {run}, {span}: nothing to replay", highlight=False)
        return
    extra = f", {result.deadlock_rows} deadlocks with their waits" if result.deadlock_rows else ""
    console.print(f"run {run}: replayed {_numbers(result.replayed)} (simulated iterations 1–{result.simulated}, "
                  f"each equal to the stored one): stored {result.fired_rows} fired rules{extra}; the run's trace "
                  f"level is now {result.trace_level}", highlight=False)


def _numbers(numbers: tuple[int, ...]) -> str:
    """``iterations 1–5, 9`` from (1, 2, 3, 4, 5, 9): consecutive runs as ranges."""
    parts, start = [], numbers[0]
    for previous, number in zip(numbers, (*numbers[1:], None)):
        if number != previous + 1:
            parts.append(str(start) if start == previous else f"{start}–{previous}")
            start = number
    return ("iteration " if len(numbers) == 1 else "iterations ") + ", ".join(parts)
