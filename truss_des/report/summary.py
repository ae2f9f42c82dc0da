"""From a stored sweep to the table Fig. 9 is drawn from: one row per method x number of HOSVs.

The report reads the experiment database only through :mod:`truss_des.db.loaders` (read-only; a
missing file is an error, nothing is created). :func:`load_selection` picks the runs — one sweep,
optionally narrowed by configuration fields — and refuses a selection that mixes configurations
(two values of ``learning.G`` in one bar would average different experiments). :func:`summarize`
turns the runs into the summary table; :func:`post_hoc_convergence` re-decides convergence under
another criterion from the stored ``iterations`` table, without rerunning anything, with the
simulation's own rule (:func:`truss_des.sim.learner.first_convergence`).

The numbers, per method x HOSVs, over the runs that finished (status ``complete``):

* ``runs``, ``converged`` — how many runs, how many reached the convergence criterion;
* ``steps_mean`` / ``steps_std`` — the solution (section 3.3): learned steps, over converged runs;
* ``iterations_mean`` / ``iterations_std`` — the computational cost: the iteration at which the run
  converged, over converged runs;
* ``iterations_bound`` — the mean over *all* runs with a non-converged run counted at its budget
  (``max_iterations``): a lower bound on the mean cost, exact when every run converged;
* ``completion_rate`` — completed iterations / all iterations, pooled over the runs;
* ``deadlocks_a`` ... ``deadlocks_other``, ``step_caps`` — how the other iterations ended (Fig. 7).

Standard deviations are sample deviations (``ddof = 1``) and are empty with fewer than two values.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from sqlalchemy import func, select

from truss_des.db import loaders
from truss_des.db.database import Database, Target, reading
from truss_des.db.models import Deadlock, Iteration
from truss_des.sim.learner import first_convergence
from truss_des.vocabulary import DEADLOCK_KIND_COLUMNS, METHODS

__all__ = ["KIND_COLUMNS", "SUMMARY_COLUMNS", "ReportError", "Selection", "first_convergence", "flatten",
           "load_selection", "post_hoc_convergence", "summarize", "summary_markdown"]

# how the iterations that did not complete ended: the runs table's counters (truss_des.sim.records)
KIND_COLUMNS = (*DEADLOCK_KIND_COLUMNS, "step_caps")
SUMMARY_COLUMNS = (
    "method", "hosv", "runs", "converged", "steps_mean", "steps_std", "iterations_mean", "iterations_std",
    "iterations_bound", "budget", "best_steps_mean", "iterations_total", "completed_iterations",
    "completion_rate", *KIND_COLUMNS,
)
# fields that vary inside one Fig. 9 (the bars and the replicates); everything else must agree
_PER_BAR = ("seed", "hosv", "learning.method")


class ReportError(ValueError):
    """The database holds nothing the report can use as asked; the message says what to give instead."""


@dataclass(frozen=True)
class Selection:
    """The runs one report is about, with their iterations and where they came from."""

    runs: pd.DataFrame
    iterations: pd.DataFrame
    sweep_id: int | None = None
    sweep_name: str | None = None
    spec: dict[str, Any] | None = None
    base: dict[str, Any] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)
    where: dict[str, Any] = field(default_factory=dict)


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"learning": {"G": 0.5}}`` -> ``{"learning.G": 0.5}``."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def as_dict(value: Any) -> dict[str, Any]:
    return json.loads(value) if isinstance(value, str) else dict(value)


def _choose_sweep(url: Database, sweep_id: int | None) -> tuple[int | None, str | None, dict | None]:
    sweeps = loaders.load_sweeps(url)
    if sweep_id is not None:
        found = sweeps[sweeps["id"] == sweep_id]
        if found.empty:
            raise ReportError(f"no sweep {sweep_id} in the database; {_listing(url, sweeps)}")
        row = found.iloc[0]
        return int(row["id"]), str(row["name"]), as_dict(row["spec"])
    if len(sweeps) == 1:
        row = sweeps.iloc[0]
        return int(row["id"]), str(row["name"]), as_dict(row["spec"])
    if sweeps.empty:
        return None, None, None
    raise ReportError(f"the database holds {len(sweeps)} sweeps; choose one with --sweep ID. {_listing(url, sweeps)}")


def _listing(url: Database, sweeps: pd.DataFrame) -> str:
    if sweeps.empty:
        return "it holds no sweeps"
    counts = loaders.load_runs(url)["sweep_id"].value_counts()
    items = [f"{int(r.id)} {r.name!r} ({int(counts.get(r.id, 0))} runs)" for r in sweeps.itertuples()]
    return "sweeps: " + "; ".join(items)


def _matches(config: dict[str, Any], where: Mapping[str, Any]) -> bool:
    flat = flatten(config)
    return all(flat.get(key) == value for key, value in where.items())


def _check_where(runs: pd.DataFrame, where: Mapping[str, Any]) -> None:
    if runs.empty:
        return
    known = set(flatten(runs["config"].iloc[0]))
    for key in where:
        if key not in known:
            raise ReportError(f"--where {key}: not a configuration field; fields: {', '.join(sorted(known))}")


def _common_base(runs: pd.DataFrame) -> dict[str, Any]:
    """The configuration every selected run shares, or an error naming the fields that differ."""
    flats = [{k: v for k, v in flatten(c).items() if k not in _PER_BAR} for c in runs["config"]]
    first = flats[0]
    differing = sorted({key for flat in flats for key in set(first) | set(flat) if flat.get(key) != first.get(key)})
    if differing:
        values = {key: sorted({json.dumps(flat.get(key)) for flat in flats}) for key in differing}
        shown = "; ".join(f"{key} in {{{', '.join(v)}}}" for key, v in values.items())
        raise ReportError(f"the selected runs mix configurations ({shown}); narrow them with --where FIELD=VALUE, "
                          f"e.g. --where {differing[0]}={values[differing[0]][0]}")
    return first


def load_selection(url: Target, sweep_id: int | None = None,
                   where: Mapping[str, Any] | None = None) -> Selection:
    """The finished runs of one sweep (the only one, or ``sweep_id``), narrowed by ``where``, with iterations.

    ``where`` maps dotted configuration fields to values (``{"learning.G": 0.25}``). Runs that did not
    finish (status other than ``complete``) are left out and counted in ``skipped``.
    """
    where = dict(where or {})
    url = Database.of(url)  # once: every loader below reads this one value
    chosen, name, spec = _choose_sweep(url, sweep_id)
    runs = loaders.load_runs(url, sweep_id=chosen) if chosen is not None else loaders.load_runs(url)
    if runs.empty:
        raise ReportError("the database holds no runs" + (f" in sweep {chosen}" if chosen is not None else ""))
    runs = runs.assign(config=[as_dict(c) for c in runs["config"]])
    _check_where(runs, where)
    if where:
        runs = runs[[_matches(c, where) for c in runs["config"]]]
        if runs.empty:
            raise ReportError(f"no run matches --where {_where_text(where)}")
    skipped = {str(k): int(v) for k, v in runs.loc[runs["status"] != "complete", "status"].value_counts().items()}
    runs = runs[runs["status"] == "complete"]
    if runs.empty:
        raise ReportError(f"none of the selected runs finished (statuses: {skipped}); finish the sweep first")
    base = _common_base(runs)
    runs = runs.sort_values(["method", "hosv", "seed", "id"], kind="stable").reset_index(drop=True)
    iterations = loaders.load_iterations(url, run_id=[int(i) for i in runs["id"]])
    iterations = iterations[["run_id", "number", "outcome", "steps", "deadlock_kind"]]
    return Selection(runs=runs, iterations=iterations.reset_index(drop=True), sweep_id=chosen, sweep_name=name,
                     spec=spec, base=base, skipped=skipped, where=where)


def _where_text(where: Mapping[str, Any]) -> str:
    return " ".join(f"{k}={v}" for k, v in where.items())


# -- convergence after the fact -------------------------------------------------------------------

def post_hoc_convergence(selection: Selection, window: int, tolerance: float) -> Selection:
    """The selection with convergence re-decided from the stored iterations under another criterion.

    The learning itself does not depend on the criterion (it only decides when a run stops), so a
    run that went on to its budget is re-decided exactly. A run that *stopped* because it met the
    stored criterion is known only up to that iteration: if the new criterion is not met by then,
    the run is marked ``censored`` (its outcome under the new criterion is unknown without
    rerunning it, see :func:`truss_des.report.sensitivity.resolve_censored`) and counted as not
    converged.
    """
    if window < 1 or not 0 <= tolerance <= 1:
        raise ReportError(f"convergence window must be >= 1 and tolerance in [0, 1] (got {window}, {tolerance})")
    grouped = {int(k): g for k, g in selection.iterations.groupby("run_id", sort=True)}
    rows = []
    for run in selection.runs.itertuples(index=False):
        its = grouped.get(int(run.id))
        outcomes = [] if its is None else its["outcome"].tolist()
        steps = [] if its is None else its["steps"].tolist()
        at, learned = first_convergence(outcomes, steps, window, tolerance)
        stopped_early = bool(run.converged) and int(run.iterations) < int(run.max_iterations)
        rows.append({"converged": at is not None, "convergence_iteration": at, "learned_steps": learned,
                     "censored": at is None and stopped_early})
    updated = selection.runs.copy()
    for column in ("converged", "convergence_iteration", "learned_steps", "censored"):
        updated[column] = [row[column] for row in rows]
    updated["convergence_iteration"] = updated["convergence_iteration"].astype(float)
    updated["learned_steps"] = updated["learned_steps"].astype(float)
    base = dict(selection.base)
    base["convergence.window"], base["convergence.tolerance"] = window, tolerance
    return Selection(runs=updated, iterations=selection.iterations, sweep_id=selection.sweep_id,
                     sweep_name=selection.sweep_name, spec=selection.spec, base=base, skipped=selection.skipped,
                     where=selection.where)


# -- the summary table ----------------------------------------------------------------------------

def _mean_std(values: list[float]) -> tuple[float, float]:
    if not values:
        return math.nan, math.nan
    array = np.asarray(values, dtype=float)
    return float(array.mean()), float(array.std(ddof=1)) if len(array) > 1 else math.nan


def _summary_row(method: str, hosv: int, group: pd.DataFrame) -> dict[str, Any]:
    done = group[group["converged"].fillna(False).astype(bool)]
    steps = [float(v) for v in done["learned_steps"]]
    iters = [float(v) for v in done["convergence_iteration"]]
    budget = int(group["max_iterations"].max())
    bound = [float(r.convergence_iteration) if bool(r.converged) else float(r.max_iterations)
             for r in group.itertuples(index=False)]
    best = [float(v) for v in group["best_steps"] if v is not None and not pd.isna(v)]
    total = int(group["iterations"].sum())
    completed = int(group["completed_iterations"].sum())
    steps_mean, steps_std = _mean_std(steps)
    iters_mean, iters_std = _mean_std(iters)
    row = {
        "method": method, "hosv": int(hosv), "runs": len(group), "converged": len(done),
        "steps_mean": steps_mean, "steps_std": steps_std, "iterations_mean": iters_mean,
        "iterations_std": iters_std, "iterations_bound": float(np.mean(bound)), "budget": budget,
        "best_steps_mean": float(np.mean(best)) if best else math.nan, "iterations_total": total,
        "completed_iterations": completed, "completion_rate": completed / total if total else math.nan,
    }
    row.update({column: int(group[column].fillna(0).sum()) for column in KIND_COLUMNS})
    return row


def summarize(runs: pd.DataFrame | Selection) -> pd.DataFrame:
    """One row per method x HOSVs (sorted), with the columns of :data:`SUMMARY_COLUMNS`."""
    frame = runs.runs if isinstance(runs, Selection) else runs
    rows = [_summary_row(str(method), int(hosv), group)
            for (method, hosv), group in frame.groupby(["method", "hosv"], sort=True)]
    table = pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))
    order = {m: i for i, m in enumerate(METHODS)}
    table = table.sort_values(["method", "hosv"], key=lambda s: s.map(order) if s.name == "method" else s)
    return table.reset_index(drop=True)


SUBKIND_COLUMNS = ("method", "hosv", "kind", "subkind", "deadlocks", "share", "runs")


def deadlock_subkinds(url: Target, selection: Selection) -> pd.DataFrame:
    """Deadlocks per method x HOSVs x kind x sub-kind, with the share of the cell's deadlocks.

    A separate table (``deadlock_subkinds.csv``) so that ``summary.csv`` keeps its columns. Read from the
    iteration rows, which every trace level stores (``iterations.deadlock_kind`` and, since schema revision
    0005, ``iterations.deadlock_subkind``), so runs stored with ``--trace outcomes`` — no ``deadlocks`` rows —
    count too; an iteration stored before 0005 takes the sub-kind of its ``deadlocks`` row. Deadlocks stored
    before revision 0004 have no sub-kind and are counted as ``unrecorded`` (``truss-des audit`` derives it
    for one deadlock from its stored waits).
    """
    ids = [int(i) for i in selection.runs["id"]]
    deadlocks = _deadlock_iterations(url, ids)
    cells = selection.runs[["id", "method", "hosv"]].rename(columns={"id": "run_id"})
    data = deadlocks.merge(cells, on="run_id")
    if data.empty:
        return pd.DataFrame(columns=list(SUBKIND_COLUMNS))
    data["subkind"] = data["subkind"].fillna("unrecorded")
    table = (data.groupby(["method", "hosv", "kind", "subkind"], sort=True)
             .agg(deadlocks=("run_id", "size"), runs=("run_id", "nunique")).reset_index())
    totals = table.groupby(["method", "hosv"])["deadlocks"].transform("sum")
    table["share"] = (table["deadlocks"] / totals).round(4)
    table["hosv"] = table["hosv"].astype(int)
    return table[list(SUBKIND_COLUMNS)].sort_values(["method", "hosv", "kind", "subkind"]).reset_index(drop=True)


def _deadlock_iterations(url: Target, ids: list[int]) -> pd.DataFrame:
    """``run_id, kind, subkind`` of every deadlocked iteration of the runs ``ids``, from the iteration rows
    (the sub-kind from ``deadlocks.subkind`` where the iteration row has none: stored before 0005)."""
    its, heads = Iteration.__table__, Deadlock.__table__
    frames = []
    with reading(url) as connection:
        for start in range(0, len(ids), 500):
            # the deadlocks view is only read where the iteration row has no sub-kind (COALESCE stops at
            # the first non-NULL argument on SQLite and PostgreSQL): decoding every deadlock would cost more
            stored = (select(heads.c.subkind).where(heads.c.run_id == its.c.run_id, heads.c.iteration == its.c.number)
                      .scalar_subquery())
            query = (select(its.c.run_id, its.c.deadlock_kind.label("kind"),
                            func.coalesce(its.c.deadlock_subkind, stored).label("subkind"))
                     .where(its.c.run_id.in_(ids[start:start + 500]), its.c.deadlock_kind.is_not(None))
                     .order_by(its.c.run_id, its.c.number))
            frames.append(pd.read_sql(query, connection))
    if not frames:
        return pd.DataFrame(columns=["run_id", "kind", "subkind"])
    return pd.concat(frames, ignore_index=True)


def subkinds_markdown(table: pd.DataFrame) -> str:
    """The sub-kind table as Markdown (one row per method x HOSVs x kind x sub-kind)."""
    lines = ["| method | HOSVs | kind | sub-kind | deadlocks | share |", "|---|---:|---|---|---:|---:|"]
    for r in table.itertuples():
        lines.append(f"| {r.method} | {r.hosv} | {r.kind} | {r.subkind} | {r.deadlocks} | {r.share:.1%} |")
    return "\n".join(lines) + "\n"


def summary_markdown(table: pd.DataFrame) -> str:
    """The summary as a Markdown table people can read (mean ± std; — where nothing converged)."""
    header = ("| method | HOSVs | converged | steps after learning | iterations until learning | "
              "iterations (bound) | completion rate | deadlocks a / b / c / other | step caps |")
    lines = [header, "|" + "---|" * 9]
    for r in table.itertuples(index=False):
        kinds = " / ".join(str(int(getattr(r, k))) for k in KIND_COLUMNS[:4])
        lines.append(
            f"| ({r.method}) | {r.hosv} | {r.converged}/{r.runs} | {_pm(r.steps_mean, r.steps_std)} | "
            f"{_pm(r.iterations_mean, r.iterations_std)} | {_num(r.iterations_bound)} | "
            f"{_num(100 * r.completion_rate)} % | {kinds} | {int(r.step_caps)} |")
    return "\n".join(lines) + "\n"


def _num(value: float, digits: int = 1) -> str:
    return "—" if value is None or pd.isna(value) else f"{value:.{digits}f}"


def _pm(mean: float, std: float) -> str:
    if pd.isna(mean):
        return "—"
    return f"{mean:.1f}" if pd.isna(std) else f"{mean:.1f} ± {std:.1f}"
