"""``truss-des sweep``: a grid of runs in parallel, resumable, on this machine or a Dask cluster.

The command parses options into a :class:`~truss_des.sweep.grid.SweepSpec`, calls
:func:`truss_des.sweep.run_sweep` (or :func:`~truss_des.sweep.preview` for ``--dry-run``) and prints;
every decision lives in :mod:`truss_des.sweep`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Optional

import typer
from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                           TimeRemainingColumn)
from rich.table import Table

from truss_des.cli.common import DEFAULT_DB, console, err_console, parse_db, user_errors
from truss_des.cli.output import Format, print_json
from truss_des.config import ConfigError
from truss_des.errors import EXIT_RUNTIME
from truss_des.stopping import Stopper
from truss_des.sweep import grid as grids
from truss_des.sweep.executors import EXECUTORS, check_executor
from truss_des.sweep.sweep import Plan, SweepReport, collect, preview, run_sweep, summary_points, summary_rows

EPILOG = (
    "Examples:\n\n"
    "  truss-des sweep                       (the smoke preset into truss-des.db)\n\n"
    "  truss-des sweep --methods a,b,c,d,e --hosv 5-10 --seeds 5 --db paper.db\n\n"
    "  truss-des sweep --preset paper --db paper.db --workers 2\n\n"
    "  truss-des sweep --preset paper --db paper.db --trace iterations   (all but the fired rules)\n\n"
    "  truss-des sweep --config sweep.toml --grid learning.G=0.25,0.5,0.75 --dry-run\n\n"
    "  truss-des sweep --preset paper --executor dask --scheduler tcp://host:8786 "
    "--db postgresql://user@host/db\n\n"
    "Run the same command again after an interruption: complete runs are reused, the rest computed."
)


def build_cli_spec(config: Path | None, preset: str | None, methods: str | None, hosv: str | None,
                   grid: list[str] | None, sets: list[str] | None, seeds: int | None,
                   root_seed: int | None, name: str | None, trace: str | None = None) -> grids.SweepSpec:
    """The sweep the options describe; with no grid source at all, the smoke preset."""
    if config is not None and preset is not None:
        raise ConfigError("give either --config or --preset, not both")
    entries: dict[str, list[Any]] = {}
    if methods is not None:
        entries["learning.method"] = grids.parse_values(methods)
    if hosv is not None:
        entries["hosv"] = grids.parse_values(hosv)
    for text in grid or []:
        key, values = grids.parse_grid_option(text)
        entries[key] = values
    if config is not None:
        data = grids.load_spec(config)
    elif preset is not None:
        data = grids.load_preset(preset)
    elif not entries:
        data = grids.load_preset("smoke")
    else:
        data = {}
    return grids.build_spec(data, grid=entries, sets=sets, seeds=seeds, root_seed=root_seed, name=name, trace=trace)


def sweep(
    methods: Annotated[Optional[str], typer.Option(help="Methods of Fig. 3 to sweep, e.g. a,b,c,d,e.")] = None,
    hosv: Annotated[Optional[str], typer.Option(help="Team sizes to sweep, e.g. 5-10 or 5,7,9.")] = None,
    seeds: Annotated[Optional[int], typer.Option(help="Replicates per grid point (seeds). \\[default: 1, or the file's]")] = None,
    grid: Annotated[Optional[list[str]], typer.Option("--grid", "-g", help="Sweep any field: FIELD=V1,V2,... e.g. learning.G=0.25,0.5 (repeatable).")] = None,
    set_: Annotated[Optional[list[str]], typer.Option("--set", "-s", help="Fix a field of the base configuration, e.g. convergence.max_iterations=200 (repeatable).")] = None,
    config: Annotated[Optional[Path], typer.Option("--config", "-c", help="Sweep TOML file: a run configuration plus a \\[grid] table (docs/sweep.md).")] = None,
    preset: Annotated[Optional[str], typer.Option(help="A shipped sweep: paper (150 runs of section 4.1), smoke (8 tiny runs), reproduction (the factorial study of issue 12) or reproduction-smoke (8 tiny runs of it).")] = None,
    db: Annotated[str, typer.Option(help="SQLite file or SQLAlchemy URL to store the runs in.")] = DEFAULT_DB,
    trace: Annotated[Optional[str], typer.Option(help="How much of each run to store: full | iterations | outcomes (docs/sweep.md). \\[default: the file's trace key, or full]")] = None,
    name: Annotated[Optional[str], typer.Option(help="Label stored with the sweep. \\[default: the file's or 'sweep']")] = None,
    root_seed: Annotated[Optional[int], typer.Option(help="Root seed every run seed derives from. \\[default: 0]")] = None,
    workers: Annotated[Optional[int], typer.Option(help="Worker processes for --executor process. \\[default: number of cores]")] = None,
    executor: Annotated[str, typer.Option(help=f"Where runs are computed: {', '.join(EXECUTORS)}.")] = "process",
    scheduler: Annotated[Optional[str], typer.Option(help="Dask scheduler address for --executor dask, e.g. tcp://host:8786.")] = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="List the runs it would compute and those already stored; change nothing.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar; print only the final report.")] = False,
    format_: Annotated[Format, typer.Option("--format", "-f", help="How to print the plan (--dry-run) or the final report: table, or json for scripts (docs/sweep.md, 'Output for scripts').")] = Format.table,
) -> None:
    """Run a grid of learning runs (methods x team sizes x seeds x any field), resumably and in parallel."""
    as_json = format_ == Format.json
    with user_errors(lambda: _interrupted(db)), Stopper():  # SIGINT/SIGTERM: exit 130, runs in progress stored 'interrupted'
        spec = build_cli_spec(config, preset, methods, hosv, grid, set_, seeds, root_seed, name, trace)
        check_executor(executor, workers, scheduler)  # before anything is opened, --dry-run too
        if workers is not None and executor != "process" and not quiet:
            err_console.print(f"note: --workers applies to --executor process; {executor} ignores it")
        database = parse_db(db)
        if dry_run:
            the_plan = preview(spec, database)
            print_json(plan_data(the_plan)) if as_json else _print_plan(the_plan)
            return
        report = _execute(spec, database, executor, workers, scheduler, quiet or as_json)
        rows = collect(database, report.plan)
        print_json(report_data(report, rows, database)) if as_json else _print_report(report, rows)
    if report.failed:
        for outcome in report.failed[:3]:
            err_console.print(f"[bold red]run {outcome.key} failed:[/]\n{outcome.error}", highlight=False)
        raise typer.Exit(EXIT_RUNTIME)


sweep.__doc__ += "\n\n" + EPILOG


def _execute(spec, db, executor, workers, scheduler, quiet) -> SweepReport:
    columns = [TextColumn("[bold]runs"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
               TextColumn("eta"), TimeRemainingColumn(), TextColumn("{task.fields[latest]}")]
    with Progress(*columns, console=console, disable=quiet, transient=True) as progress:
        state: dict[str, Any] = {}

        def on_plan(plan: Plan) -> None:
            if not quiet:
                console.print(f"sweep {spec.name!r}: {len(plan.runs)} runs, {len(plan.reused)} already stored, "
                              f"{len(plan.todo)} to compute → {db}"
                              + (f" (trace {spec.trace})" if spec.trace != "full" else ""), highlight=False)
            state["task"] = progress.add_task("runs", total=len(plan.todo), latest="")

        def on_result(run, outcome) -> None:
            progress.update(state["task"], advance=1, latest=f"{run.label()}: {_result_text(outcome)}")

        return run_sweep(spec, db, executor=executor, workers=workers, scheduler=scheduler,
                         on_plan=on_plan, on_result=on_result)


def _result_text(outcome) -> str:
    summary = outcome.summary
    if outcome.status == "stored":
        return "stored by an earlier attempt"
    if summary is None:
        return outcome.status
    if summary.converged:
        return f"converged at {summary.convergence_iteration}, {summary.learned_steps:g} steps"
    return f"not converged in {summary.iterations}"


def _print_plan(plan: Plan) -> None:
    table = Table(title=f"sweep {plan.spec.name!r}: {len(plan.runs)} runs, {len(plan.reused)} stored, "
                        f"{len(plan.todo)} to compute", title_justify="left")
    for column in ("#", "run key", *plan.spec.fields, "replicate", "seed", "status"):
        table.add_column(column)
    for run in plan.runs:
        status = "stored" if run.key in plan.stored else "to compute"
        table.add_row(str(run.index), run.key, *(str(v) for v in run.values(plan.spec.fields)), str(run.replicate),
                      str(run.config.seed), status)
    console.print(table)


SUMMARY_CAPTION = ("runs: stored complete / planned; converged: of the complete ones. Iterations to converge and "
                   "learned steps: means over the converged runs only (— where none converged). Fewest steps: "
                   "mean over the complete runs of each run's fewest steps in a completed iteration (— where no "
                   "iteration completed).")


def _interrupted(db: str) -> str:
    return (f"finished runs are stored complete in {db}, runs in progress are stored 'interrupted' with the "
            "iterations they had finished; run the same command again to resume (complete runs are reused, "
            "the others computed again)")


def plan_data(plan: Plan) -> dict[str, Any]:
    """``sweep --dry-run --format json``: the sweep and every run it would compute or reuse."""
    return {"name": plan.spec.name, "fields": list(plan.spec.fields), "runs": len(plan.runs),
            "stored": len(plan.reused), "to_compute": len(plan.todo), "trace": plan.spec.trace,
            "planned": [{"index": run.index, "run_key": run.key, "values": dict(zip(plan.spec.fields,
                                                                                       run.values(plan.spec.fields))),
                         "replicate": run.replicate, "seed": run.config.seed,
                         "status": "stored" if run.key in plan.stored else "to compute"} for run in plan.runs]}


def report_data(report: SweepReport, rows: dict[str, dict[str, Any]], db) -> dict[str, Any]:
    """``sweep --format json``: what was computed, reused and failed, and the results per grid point."""
    plan = report.plan
    return {"name": plan.spec.name, "sweep_id": report.sweep_id, "db": str(db), "fields": list(plan.spec.fields),
            "runs": len(plan.runs), "computed": len(report.computed), "reused": len(plan.reused),
            "failed": [{"run_key": o.key, "status": o.status, "error": o.error} for o in report.failed],
            "wall_time": round(report.wall_time, 3), "executor": report.executor, "workers": report.workers,
            "points": summary_points(plan, rows)}


def _print_report(report: SweepReport, rows: dict[str, dict[str, Any]]) -> None:
    plan = report.plan
    console.print(
        f"{len(report.computed)} runs computed, {len(plan.reused)} reused, {len(report.failed)} failed "
        f"in {report.wall_time:.1f} s ({report.executor}"
        + (f", {report.workers} worker{'s' if report.workers != 1 else ''})" if report.workers else ")"),
        highlight=False)
    table = Table(title="results per grid point", title_justify="left", caption=SUMMARY_CAPTION,
                  caption_justify="left")
    for dotted in plan.spec.fields:
        table.add_column(dotted.rsplit(".", 1)[-1], justify="right")  # 'method', not 'learning.method'
    for column in ("runs", "converged", "iterations to converge", "learned steps", "fewest steps"):
        table.add_column(column, justify="right")
    for row in summary_rows(plan, rows):
        table.add_row(*(str(v) for v in row))
    console.print(table)
