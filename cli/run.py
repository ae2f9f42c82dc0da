"""``truss-des run``: one learning run, with progress, a summary, and its trace stored in the database."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Optional

import typer
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from truss_des.cli.common import DEFAULT_DB, console, err_console, parse_db, user_errors
from truss_des.cli.output import Format, print_json
from truss_des.config import Config, load_config, toml_spelling
from truss_des.runner import RunResult, execute
from truss_des.stopping import Stopper
from truss_des.trace import DEFAULT_TRACE, check_trace
from truss_des.vocabulary import METHODS, TRACE_LEVELS

# --method's help, from the vocabulary and the configuration's default
_METHODS = ", ".join(METHODS[:-1]) + f" or {METHODS[-1]}"
_DEFAULT_METHOD = Config.model_fields["learning"].default.method


def field_reference(model: Any = Config, prefix: str = "") -> list[str]:
    """One line per configuration field: dotted name, default and the allowed values. The default is
    spelt as ``--set`` takes it (``true``, ``"e"``, ``none`` for unset), so it can be typed back."""
    lines = []
    for name, info in model.model_fields.items():
        annotation = info.annotation
        if hasattr(annotation, "model_fields"):
            lines += field_reference(annotation, f"{prefix}{name}.")
            continue
        default = info.get_default(call_default_factory=True)
        lines.append(f"{prefix}{name} = {toml_spelling(default)}: {info.description}")
    return lines


EPILOG = (
    "Examples:\n\n"
    "  truss-des run --method e --hosv 7 --seed 3\n\n"
    "  truss-des run --config run.toml --set learning.G=0.25 --db results.db\n\n"
    "  truss-des run --method e --hosv 7 --trace outcomes   (no fired rules or deadlock snapshots stored)\n\n"
    "  truss-des run --set learning.learner=q-learning --hosv 7 --seed 3   (the Q-learning baseline, "
    "docs/model.md open choice 13)\n\n"
    "  truss-des run --hosv 7 --set 'faults.events=[{hosv=2, iteration=300, step=10, mode=\"stop\"}]'   "
    "(HOSV 2 fails; docs/model.md, Faults)\n\n"
    "Every configuration field (set with --set FIELD=VALUE or in the --config TOML file; values in TOML "
    "syntax, a bare word is a string, none unsets an optional field), with its default:\n\n"
    + "\n\n".join("  " + escape(line) for line in field_reference())  # "[floor, 1]" is not rich markup
)


def _summary_table(result: RunResult) -> Table:
    summary = result.summary
    table = Table(title="learning run", show_header=False, title_justify="left")
    frozen = summary.frozen_at
    impossible = summary.impossible_at
    table.add_row("converged", "yes" if summary.converged else
                  f"no (stopped after iteration {impossible}: the truss can no longer be built)" if impossible
                  else "no (iteration budget exhausted)" if frozen is None
                  else f"no (frozen at iteration {frozen}: every later iteration would repeat it)")
    if impossible is not None:  # faults (issue 15): say why, instead of burning the budget
        table.add_row("task impossible", f"after iteration {impossible}: {summary.impossible_reason}")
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
    set_: Annotated[Optional[list[str]], typer.Option("--set", "-s", help="Override one field, e.g. learning.G=0.25 (repeatable; learning.floor=none unsets an optional field).")] = None,
    db: Annotated[str, typer.Option(help="SQLite file or SQLAlchemy URL to store the run in.")] = DEFAULT_DB,
    store: Annotated[bool, typer.Option("--store/--no-store", help="Store the run in --db (as much of it as --trace says).")] = True,
    trace: Annotated[str, typer.Option(help=f"How much of the run to store: {' | '.join(TRACE_LEVELS)} — full = everything; "
                                            "iterations = all but the fired rules; outcomes = the run, its rule "
                                            "strengths and its iteration rows (docs/schema.md).")] = DEFAULT_TRACE,
    again: Annotated[bool, typer.Option("--again", help="Compute and store the run even if --db already holds it complete (same configuration and seed): a second row with the same fingerprint.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar; print only the summary.")] = False,
    format_: Annotated[Format, typer.Option("--format", "-f", help="How to print the summary: table, or json for scripts.")] = Format.table,
) -> None:
    """Run one learning run: iterate from the JEM until the steps converge or the budget runs out.

    A run is a function of its configuration and seed: when --db already holds this one complete, it is
    shown from there and not computed again (as a sweep reuses runs); --again stores a new one anyway."""
    as_json = format_ == Format.json
    progress = _Progress()
    with user_errors(lambda: progress.interrupted(db if store else None)), Stopper() as stops:  # exit 130
        level = check_trace(trace)
        cfg = load_config(config, {"learning.method": method, "hosv": hosv, "seed": seed}, set_)
        reused = None
        if store:
            from truss_des.db.store import open_store

            database = parse_db(db)
            if not again:  # looked up before the store opens (a stored run is reused without opening it)
                from truss_des.db.runs import find_complete

                reused = find_complete(database, cfg.fingerprint(), level)
            # the trace is committed by a writer process of its own while the run goes on (truss_des.db.background)
            with open_store(database, background=True, trace=level) as sink:  # every check of --db first
                if reused is not None:
                    result = _stored(reused)
                    err_console.print(
                        f"run {reused['id']} in {db} is this run already (same configuration and seed, fingerprint "
                        f"{reused['config_fingerprint']}), stored complete: shown from there, not computed again; "
                        "--again computes and stores it anew", highlight=False, soft_wrap=True)
                else:
                    result = _learn(cfg, progress.watching(sink), quiet or as_json, stops, progress)
        else:
            result = _learn(cfg, None, quiet or as_json, stops, progress)
    if as_json:
        print_json(run_data(cfg, result, reused is not None, str(db) if store else None))
    else:
        console.print(_summary_table(result))


def run_data(cfg: Config, result: RunResult, reused: bool, db: str | None) -> dict[str, Any]:
    """``run --format json``: the run's identity, where it is stored, and its summary."""
    summary = result.summary
    return {"run_id": result.run_id, "db": db, "reused": reused, "method": cfg.method, "hosv": cfg.hosv,
            "seed": cfg.seed, "learner": cfg.learning.learner, "config_fingerprint": cfg.fingerprint(),
            "converged": summary.converged, "iterations": summary.iterations,
            "convergence_iteration": summary.convergence_iteration, "learned_steps": summary.learned_steps,
            "best_steps": summary.best_steps, "completed_iterations": summary.completed_iterations,
            "deadlocks_by_kind": dict(summary.deadlocks_by_kind), "step_caps": summary.step_caps,
            "frozen_at": summary.frozen_at, "fired_rules": result.fired_rules,
            "wall_time": round(result.wall_time, 3)}


def _stored(row: dict[str, Any]) -> RunResult:
    from truss_des.db.runs import stored_summary

    return RunResult(row["id"], stored_summary(row), float(row["wall_time"] or 0.0), int(row["fired_rules"]))


class _Progress:
    """What an interruption message needs: the stored run's id and how many iterations it got through."""

    def __init__(self) -> None:
        self.run_id: int | None = None
        self.iterations = 0

    def watching(self, sink):
        progress = self

        class Watched:
            def begin_run(self, *args, **kwargs):
                progress.run_id = sink.begin_run(*args, **kwargs)
                return progress.run_id

            def __getattr__(self, name):
                return getattr(sink, name)

        return Watched()

    def interrupted(self, db: str | None) -> str:
        done = f"{self.iterations} iteration{'s' if self.iterations != 1 else ''} finished"
        if db is None or self.run_id is None:
            return f"{done}, nothing stored (--no-store)" if db is None else "nothing was stored"
        return (f"{done}; run {self.run_id} is stored in {db} with status 'interrupted' and the iterations it "
                "finished; run the same command again to compute it in full (truss-des runs --status interrupted "
                "lists such runs)")


run.__doc__ += "\n\n" + EPILOG  # typer shows the docstring as help; the epilog lists every field


def _learn(cfg: Config, sink, quiet: bool, stops: Stopper, watch: _Progress) -> RunResult:
    budget = cfg.convergence.max_iterations
    columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[latest]}"), TimeElapsedColumn()]
    with Progress(*columns, console=console, disable=quiet, transient=True) as progress:
        learner = {"none": "untrained play", "q-learning": "Q-learning"}.get(cfg.learning.learner, f"method ({cfg.method})")
        task = progress.add_task(f"{learner}, {cfg.hosv} HOSVs, seed {cfg.seed}", total=budget, latest="")

        def update(record, run) -> None:
            watch.iterations = record.number
            latest = f"#{record.number} {record.outcome.value} in {record.steps} steps"
            progress.update(task, completed=record.number, latest=latest)

        return execute(cfg, sink, update, stop=stops)
