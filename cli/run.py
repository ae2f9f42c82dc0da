"""``truss-des run``: one learning run, with progress, a summary, and its trace stored in the database."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from truss_des.cli.common import DEFAULT_DB, console, parse_db, user_errors
from truss_des.config import Config, load_config
from truss_des.runner import RunResult, execute
from truss_des.stopping import Stopper
from truss_des.trace import DEFAULT_TRACE, check_trace
from truss_des.vocabulary import METHODS, TRACE_LEVELS

# --method's help, from the vocabulary and the configuration's default
_METHODS = ", ".join(METHODS[:-1]) + f" or {METHODS[-1]}"
_DEFAULT_METHOD = Config.model_fields["learning"].default.method


def field_reference(model: Any = Config, prefix: str = "") -> list[str]:
    """One line per configuration field: dotted name, default and the allowed values."""
    lines = []
    for name, info in model.model_fields.items():
        annotation = info.annotation
        if hasattr(annotation, "model_fields"):
            lines += field_reference(annotation, f"{prefix}{name}.")
            continue
        default = info.get_default(call_default_factory=True)
        lines.append(f"{prefix}{name} = {default!r}: {info.description}")
    return lines


EPILOG = (
    "Examples:\n\n"
    "  truss-des run --method e --hosv 7 --seed 3\n\n"
    "  truss-des run --config run.toml --set learning.G=0.25 --db results.db\n\n"
    "  truss-des run --method e --hosv 7 --trace outcomes   (no fired rules or deadlock snapshots stored)\n\n"
    "  truss-des run --set learning.learner=q-learning --hosv 7 --seed 3   (the Q-learning baseline, "
    "docs/model.md open choice 13)\n\n"
    "Every configuration field (set with --set FIELD=VALUE or in the --config TOML file):\n\n"
    + "\n\n".join("  " + line for line in field_reference())
)


def _summary_table(result: RunResult) -> Table:
    summary = result.summary
    table = Table(title="learning run", show_header=False, title_justify="left")
    frozen = summary.frozen_at
    table.add_row("converged", "yes" if summary.converged else "no (iteration budget exhausted)" if frozen is None
                  else f"no (frozen at iteration {frozen}: every later iteration would repeat it)")
    table.add_row("iterations", str(summary.iterations))
    table.add_row("frozen at", "—" if frozen is None else f"iteration {frozen} (stopped there)")
    table.add_row("steps of the learned plan", "—" if summary.learned_steps is None else f"{summary.learned_steps:g}")
    table.add_row("fewest steps seen", "—" if summary.best_steps is None else str(summary.best_steps))
    table.add_row("completed iterations", str(summary.completed_iterations))
    kinds = ", ".join(f"({k}) {v}" for k, v in summary.deadlocks_by_kind.items()) or "none"
    table.add_row("deadlocks by kind", kinds)
    table.add_row("step caps", str(summary.step_caps))
    table.add_row("fired rules", str(result.fired_rules))
    table.add_row("wall time", f"{result.wall_time:.2f} s")
    if result.run_id is not None:
        table.add_row("stored as run", str(result.run_id))
    return table


def run(
    method: Annotated[Optional[str], typer.Option(help=f"Deadlock method of Fig. 3: {_METHODS}. [default: {_DEFAULT_METHOD}]")] = None,
    hosv: Annotated[Optional[int], typer.Option(help="Number of HOSVs, 1..100 (paper: 5 to 10). [default: 5]")] = None,
    seed: Annotated[Optional[int], typer.Option(help="Random seed, 0..2^63-1. [default: 0]")] = None,
    config: Annotated[Optional[Path], typer.Option("--config", "-c", help="TOML file with any configuration fields.")] = None,
    set_: Annotated[Optional[list[str]], typer.Option("--set", "-s", help="Override one field, e.g. learning.G=0.25 (repeatable).")] = None,
    db: Annotated[str, typer.Option(help="SQLite file or SQLAlchemy URL to store the run in.")] = DEFAULT_DB,
    store: Annotated[bool, typer.Option("--store/--no-store", help="Store the run in --db (as much of it as --trace says).")] = True,
    trace: Annotated[str, typer.Option(help=f"How much of the run to store: {' | '.join(TRACE_LEVELS)} — full = everything; "
                                            "iterations = all but the fired rules; outcomes = the run, its rule "
                                            "strengths and its iteration rows (docs/schema.md).")] = DEFAULT_TRACE,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar; print only the summary.")] = False,
) -> None:
    """Run one learning run: iterate from the JEM until the steps converge or the budget runs out."""
    with user_errors(), Stopper() as stops:  # SIGINT/SIGTERM: exit 130, the run marked 'interrupted'
        level = check_trace(trace)
        cfg = load_config(config, {"learning.method": method, "hosv": hosv, "seed": seed}, set_)
        if store:
            from truss_des.db.store import open_store

            # the trace is committed by a writer process of its own while the run goes on (truss_des.db.background)
            with open_store(parse_db(db), background=True, trace=level) as sink:
                result = _learn(cfg, sink, quiet, stops)
        else:
            result = _learn(cfg, None, quiet, stops)
    console.print(_summary_table(result))


run.__doc__ += "\n\n" + EPILOG  # typer shows the docstring as help; the epilog lists every field


def _learn(cfg: Config, sink, quiet: bool, stops: Stopper) -> RunResult:
    budget = cfg.convergence.max_iterations
    columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[latest]}"), TimeElapsedColumn()]
    with Progress(*columns, console=console, disable=quiet, transient=True) as progress:
        learner = {"none": "untrained play", "q-learning": "Q-learning"}.get(cfg.learning.learner, f"method ({cfg.method})")
        task = progress.add_task(f"{learner}, {cfg.hosv} HOSVs, seed {cfg.seed}", total=budget, latest="")

        def update(record, run) -> None:
            latest = f"#{record.number} {record.outcome.value} in {record.steps} steps"
            progress.update(task, completed=record.number, latest=latest)

        return execute(cfg, sink, update, stop=stops)
