"""``truss-des optimum``: the fewest steps N HOSVs need to build the truss with global information.

Thin on purpose: parse, call :func:`truss_des.optimum.optimum.compute` (or reuse the stored row of the
same world), store, print. Bad input (HOSVs out of range, a geometry or time limit that is not allowed,
decision-point firing) is exit code 2 with what is allowed; a database that cannot be used, exit code 3.
"""

from __future__ import annotations

import json
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from truss_des.cli.common import DEFAULT_DB, console, parse_db, user_errors
from truss_des.config import load_config


class Format(str, Enum):
    text = "text"
    json = "json"


def optimum(
    hosv: Annotated[int, typer.Option(help="Number of HOSVs, 3..20 (paper: 5 to 10).")],
    geometry: Annotated[Optional[str], typer.Option(help="Truss geometry: warren or chain (truss.geometry). "
                                                         "[default: warren]")] = None,
    config: Annotated[Optional[Path], typer.Option("--config", "-c", help="TOML file with configuration fields; "
                                                   "only hosv, truss, space and iteration matter.")] = None,
    set_: Annotated[Optional[list[str]], typer.Option("--set", "-s", help="Override one field, e.g. "
                                                      "truss.triangles=2 (repeatable).")] = None,
    db: Annotated[str, typer.Option(help="SQLite file or SQLAlchemy URL: the optimum is stored in its table "
                                         "optima, and a stored one for the same world is reused.")] = DEFAULT_DB,
    store: Annotated[bool, typer.Option("--store/--no-store", help="Look up and store the result in --db.")] = True,
    format_: Annotated[Format, typer.Option("--format", "-f", help="text for people, json for scripts.")] = Format.text,
    time_limit: Annotated[float, typer.Option(help="Seconds the search may take; when it is not done by then, "
                                                   "a proven lower bound and the best schedule found are "
                                                   "printed, labelled as bounds.")] = 600.0,
) -> None:
    """The fewest steps in which N HOSVs can build the truss, with global information and perfect coordination.

    Same world as the simulation (truss, corridor, bays, claims, routine, deadlock period, step cap);
    the schedule says what each HOSV does at each step and is checked by replaying it in the
    simulator. Exact (a proven optimum), or a proven lower bound and the best schedule found when the
    time limit comes first (docs/model.md, "The optimum").

    Examples:

      truss-des optimum --hosv 7

      truss-des optimum --hosv 5 --geometry chain --format json

      truss-des optimum --hosv 3 --set truss.triangles=2 --time-limit 60 --no-store
    """
    from truss_des.optimum.optimum import compute, world_config

    with user_errors():
        from truss_des.optimum.optimum import check_request

        cfg = load_config(config, {"hosv": hosv, "truss.geometry": geometry}, set_)
        check_request(cfg, time_limit)
        found = None
        database = parse_db(db) if store else None
        if database is not None:
            from truss_des.optimum import store as optima

            found = optima.find(database, world_config(cfg).fingerprint(), time_limit)
        result = found or compute(cfg, time_limit)
        if database is not None and found is None:
            optima.save(database, result)
    if format_ is Format.json:
        typer.echo(json.dumps(result.as_json(), indent=2))
    else:
        _print(result, None if database is None else str(database))


def _print(result, where: str | None) -> None:
    from truss_des.optimum.optimum import action_grid, timeline

    if result.bound_kind == "exact":
        head = f"optimum: {result.steps} steps (exact)"
    elif result.bound_kind == "upper":
        head = f"bounds: {result.lower_bound} <= optimum <= {result.steps} steps (not proven within {result.time_limit:g} s)"
    else:
        head = f"bounds: optimum >= {result.lower_bound} steps (no schedule found within {result.time_limit:g} s)"
    console.print(f"[bold]{head}[/]  {result.hosv} HOSVs, {result.geometry} truss of {result.triangles} "
                  f"triangles", highlight=False)
    console.print(f"searched {result.expanded} states in {result.seconds:.1f} s"
                  + (" (stored earlier, reused)" if result.reused else "")
                  + (f"; stored in {where}" if where else ""), highlight=False)
    if result.schedule:
        console.print("\nschedule (S stay, B bring a beam / carry on, C go to connect / carry on, R go back), "
                      "one letter per step:", highlight=False)
        for line in action_grid(result):
            console.print("  " + line, highlight=False)
        console.print("\nwhat happens:", highlight=False)
        for line in timeline(result):
            console.print("  " + line, highlight=False)
