"""``truss-des audit``: why an iteration deadlocked, or the list of a run's deadlocks.

Thin on purpose: parse, call one function of :mod:`truss_des.audit`, print (rich text or JSON), and
draw the Gantt chart when ``--plot`` is given. Asking about something the database does not hold
(no such run or iteration, an iteration that did not deadlock) is a usage error, exit code 2, with
a message that says what is there; a database that cannot be read is exit code 3, and so is a run whose
trace is not stored and does not replay here (:mod:`truss_des.replay`).
"""

from __future__ import annotations

import json
import sys
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from truss_des.cli.common import DEFAULT_DB, console, err_console, fail, parse_db, user_errors
from truss_des.errors import EXIT_USAGE
from truss_des.vocabulary import DEADLOCK_KINDS


class Format(str, Enum):
    text = "text"
    json = "json"


# the --kind choices: the deadlock kinds' stored names (truss_des.vocabulary.DeadlockKind)
Kind = Enum("Kind", {kind: kind for kind in DEADLOCK_KINDS}, type=str)


def audit(
    run: Annotated[int, typer.Option("--run", "-r", help="Run id (runs.id) to audit.")],
    iteration: Annotated[Optional[int], typer.Option("--iteration", "-i",
                                                     help="Iteration to explain; without it, list the run's deadlocks.")] = None,
    last: Annotated[bool, typer.Option("--last", help="Explain the run's last deadlock (of --kind, if given).")] = False,
    kind: Annotated[Optional[Kind], typer.Option("--kind", "-k", help="Only deadlocks of this kind of Fig. 7.")] = None,
    db: Annotated[str, typer.Option(help="SQLite file or SQLAlchemy URL of the database.")] = DEFAULT_DB,
    format_: Annotated[Format, typer.Option("--format", "-f", help="text for people, json for scripts "
                                                                   "(shape in docs/audit.md).")] = Format.text,
    plot: Annotated[Optional[Path], typer.Option(help="Also draw the iteration as a Gantt chart to this file "
                                                      "(.png, .svg, .pdf).")] = None,
    spans: Annotated[int, typer.Option(help="Timeline spans shown per HOSV in text output.", min=1)] = 6,
) -> None:
    """Explain why an iteration deadlocked: verdict, wait-for graph, timeline, fired rules and their effect.

    A run stored with --trace iterations or outcomes is replayed in memory from its configuration and seed
    for what it lacks (nothing is written); the output says so.

    Examples:

      truss-des audit --db paper.db --run 12 --iteration 37

      truss-des audit --db paper.db --run 12 --kind c

      truss-des audit --db paper.db --run 12 --last --format json --plot timeline.png
    """
    from truss_des.audit import AuditError, audit_iteration, audit_last, list_deadlocks

    if iteration is not None and (last or kind is not None):
        raise fail("give either --iteration or --last/--kind, not both", EXIT_USAGE)
    if plot is not None and iteration is None and not last:
        raise fail("--plot draws one iteration: add --iteration N or --last", EXIT_USAGE)
    kind_value = kind.value if kind is not None else None
    with user_errors():
        database = parse_db(db)
        try:
            if iteration is not None:
                result = audit_iteration(database, run, iteration)
            elif last:
                result = audit_last(database, run, kind_value)
            else:
                result = list_deadlocks(database, run, kind_value)
        except AuditError as exc:
            raise fail(str(exc), EXIT_USAGE) from None
    if plot is not None:
        _plot(result, plot)
    if format_ is Format.json:
        sys.stdout.write(json.dumps(result.to_json(), indent=1) + "\n")
        return
    from truss_des.audit.model import Audit
    from truss_des.audit.text import render_audit, render_list

    console.print(render_audit(result, spans) if isinstance(result, Audit) else render_list(result))


def _plot(result, path: Path) -> None:
    from truss_des.audit.plot import save_timeline

    try:
        save_timeline(result, path)
    except (OSError, ValueError) as exc:  # unwritable path, unknown image format
        raise fail(f"cannot write the plot to {path}: {exc}", EXIT_USAGE) from None
    err_console.print(f"timeline written to {path}", style="dim", highlight=False)
