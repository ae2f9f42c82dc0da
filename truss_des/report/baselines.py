"""``truss-des report --study baselines``: methods (a)-(e) beside untrained play, Q-learning and the optimum.

The paper's list of what remains (§5.2.2) starts with "a comparison with other methods". The baselines preset
(``truss_des/presets/baselines.toml``) runs, in the paper's world, profit sharing with methods (a)-(e),
untrained play (``learning.learner = "none"``) and independent Q-learning (``"q-learning"``) over 5 to 10
HOSVs and 5 seeds. This module turns its stored runs into ``results/baselines/``:

* ``fig9.png`` / ``.svg`` — Fig. 9 with seven bars per team size, (a)-(e), untrained play and Q-learning, and
  the optimum as a line across each group on panel (i) when one is stored;
* ``learning_curves.png`` / ``.svg`` — steps and deadlock rate per iteration, the baselines included;
* ``summary.csv`` / ``summary.md`` — one row per method (or baseline) x HOSVs: the columns of
  :func:`truss_des.report.summary.summarize`, the mean steps of completed iterations, and the optimum with each
  method's steps as a ratio to it;
* ``comparison.csv`` — every method (a)-(e) against each baseline at each team size: who wins, and on what;
* ``README.md`` — provenance, the commands, the verdict in words computed from those numbers;
* ``configs/NAME.toml`` — the stored sweep as a sweep file (``truss-des sweep --config`` on it plans exactly
  the stored runs).

The study is chosen by ``--study baselines``; the sweep is ``--sweep ID``, or the only sweep whose name starts
with ``baselines``, or the only sweep. A run's *method* here is its learner's: the letter of its deadlock
method under profit sharing, ``untrained`` or ``q-learning`` (:func:`arm`).

**The optimum.** ``truss-des optimum`` stores the fewest steps in which N HOSVs can build the truss with global
information in table ``optima``. :func:`load_optima` takes the rows of the sweep's world (its geometry and number
of triangles) and the figure and tables use them; without one the report says "optimum not computed" and how to
compute it. Rows are matched by team size, geometry and truss size: positions and capacities must be the sweep's
too (the optimum's own configuration fingerprint says which world it solved).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from truss_des.config import METHODS, Config
from truss_des.db import loaders, optima
from truss_des.db.database import Database, Target, reading
from truss_des.report import figures
from truss_des.report.summary import ReportError, flatten, summarize
from truss_des.report import sweeps as stored_sweeps
from truss_des.report.study import provenance_lines, spec_toml
from truss_des.vocabulary import Outcome

STUDY = "baselines"
UNTRAINED, Q_LEARNING = figures.BASELINES
ARMS = (*METHODS, *figures.BASELINES)
LEARNER_ARM = {"none": UNTRAINED, "q-learning": Q_LEARNING}
# fields that vary inside the study (the bars and the replicates); every other field must agree
PER_BAR = ("seed", "hosv", "learning.method", "learning.learner")
OPTIMA_COLUMNS = ("hosv", "geometry", "steps", "bound_kind", "lower_bound")
FILES = ("fig9.png", "fig9.svg", "learning_curves.png", "learning_curves.svg", "summary.csv", "summary.md",
         "comparison.csv", "README.md")
NO_OPTIMUM = ("optimum not computed: run `truss-des optimum ...` for the sweep's team sizes into this database "
              "(table `optima`), then this report again")


@dataclass(frozen=True)
class BaselinesData:
    """The finished runs of one baselines sweep, labelled by method or baseline, with the optimum if stored."""

    sweep_id: int | None
    sweep_name: str | None
    spec: dict[str, Any]
    runs: pd.DataFrame  # the runs table, ``method`` replaced by :func:`arm`
    iterations: pd.DataFrame
    base: dict[str, Any]
    optimum: pd.DataFrame | None  # per hosv: lower, upper, exact (see optimum_bounds); None: none stored
    skipped: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class BaselinesReport:
    data: BaselinesData
    summary: pd.DataFrame
    comparison: pd.DataFrame
    files: list[Path]

    @property
    def verdict(self) -> list[str]:
        """The verdict's bullet points, one line each (what the command prints)."""
        return [line for line in verdict_lines(self.summary, self.comparison) if line.startswith("* ")]


def arm(flat: Mapping[str, Any]) -> str:
    """What a run is a bar of: its deadlock method under profit sharing, else its learner's baseline name."""
    learner = flat.get("learning.learner", "profit-sharing")  # runs stored before the field learned by profit sharing
    return LEARNER_ARM.get(learner, str(flat.get("learning.method")))


# -- reading ----------------------------------------------------------------------------------------------


def choose_sweep(url: Database, sweep_id: int | None) -> tuple[int, str, dict[str, Any]]:
    """``sweep_id``; else the only sweep named ``baselines...``; else the only sweep."""
    sweeps = loaders.load_sweeps(url)
    if sweep_id is not None:
        return stored_sweeps.chosen(stored_sweeps.sweep_by_id(sweeps, sweep_id))
    found = sweeps[sweeps["name"].astype(str).str.startswith(STUDY)]
    if found.empty:
        found = sweeps
    if len(found) != 1:
        raise ReportError(f"the database holds no single baselines sweep (sweeps: {stored_sweeps.listing(sweeps)}); "
                          "run `truss-des sweep --preset baselines --db DB` first, or name a sweep with --sweep ID")
    return stored_sweeps.chosen(found.iloc[0])


def _common_base(flats: list[dict[str, Any]]) -> dict[str, Any]:
    """The configuration every run shares (all but :data:`PER_BAR`), or an error naming what differs."""
    shared = [{k: v for k, v in flat.items() if k not in PER_BAR} for flat in flats]
    first = shared[0]
    differing = sorted({k for flat in shared for k in set(first) | set(flat) if flat.get(k) != first.get(k)})
    if differing:
        shown = "; ".join(f"{k} in {{{', '.join(sorted({json.dumps(f.get(k)) for f in shared}))}}}"
                          for k in differing)
        raise ReportError(f"the runs of the sweep mix configurations beyond method and learner ({shown}): a bar "
                          "would average different experiments; the baselines study compares learners in one world")
    return first


def load_baselines(url: Target, sweep_id: int | None = None) -> BaselinesData:
    """Read the sweep's finished runs and iterations and the stored optimum; write nothing."""
    url = Database.of(url)
    chosen, name, spec = choose_sweep(url, sweep_id)
    finished = stored_sweeps.finished_runs(url, chosen, name, spec)
    runs, flats, skipped = finished.runs, finished.flats, finished.skipped
    runs["method"] = [arm(flat) for flat in flats]
    if not set(runs["method"]) & set(figures.BASELINES):
        raise ReportError(f"sweep {chosen} {name!r} has no untrained or Q-learning runs, so it is no baselines "
                          "sweep: run `truss-des sweep --preset baselines`, or report it without --study")
    base = _common_base(flats)
    order = {m: i for i, m in enumerate(ARMS)}
    runs = runs.sort_values(["method", "hosv", "seed", "id"], key=lambda s: s.map(order) if s.name == "method" else s,
                            kind="stable").reset_index(drop=True)
    iterations = loaders.load_iterations(url, run_id=[int(i) for i in runs["id"]])
    iterations = iterations[["run_id", "number", "outcome", "steps", "deadlock_kind"]].reset_index(drop=True)
    defaults = Config().truss
    optimum = load_optima(url, base.get("truss.geometry", defaults.geometry),
                          int(base.get("truss.triangles", defaults.triangles)))
    return BaselinesData(chosen, name, spec, runs, iterations, base, optimum, skipped)


def load_optima(url: Target, geometry: str, triangles: int) -> pd.DataFrame | None:
    """The optimum per team size of the sweep's world (``geometry``, ``triangles``) from table ``optima``; None
    when no optimum of that world is stored (a database this version reads is at the head schema, so the table
    is there).

    Uses ``hosv, geometry, steps, bound_kind, lower_bound`` and combines them with :func:`optimum_bounds`."""
    with reading(Database.of(url)) as connection:
        rows = optima.load_optima(connection)
    rows = rows[(rows["geometry"] == geometry) & (rows["triangles"] == triangles)]
    if rows.empty:
        return None
    bounds = optimum_bounds(rows[list(OPTIMA_COLUMNS)].reset_index(drop=True))
    limits = rows.groupby("hosv")["time_limit"].max()  # for the README's command that stored each row
    return bounds.assign(time_limit=[float(limits[h]) for h in bounds["hosv"]])


def optimum_bounds(rows: pd.DataFrame) -> pd.DataFrame:
    """Per team size: the best proven ``lower`` bound, the best known ``upper`` bound and whether they meet.

    A row with ``bound_kind = 'exact'`` gives both; ``'upper'`` gives ``steps`` as an upper bound (a schedule
    that achieves it) and ``lower_bound``, if set, as a lower one; ``'lower'`` gives ``lower_bound`` (or
    ``steps`` when that is unset) as a lower bound. ``exact`` is true when the bounds meet."""
    out = []
    for hosv, group in rows.groupby("hosv", sort=True):
        lowers, uppers = [], []
        for r in group.itertuples(index=False):
            kind, steps = str(r.bound_kind), float(r.steps) if not pd.isna(r.steps) else math.nan
            bound = float(r.lower_bound) if r.lower_bound is not None and not pd.isna(r.lower_bound) else math.nan
            if kind == "exact":
                lowers.append(steps)
                uppers.append(steps)
            elif kind == "upper":
                uppers.append(steps)
                lowers.append(bound)
            elif kind == "lower":
                lowers.append(bound if not math.isnan(bound) else steps)
        lowers = [v for v in lowers if not math.isnan(v)]
        uppers = [v for v in uppers if not math.isnan(v)]
        lower, upper = (max(lowers) if lowers else math.nan), (min(uppers) if uppers else math.nan)
        out.append({"hosv": int(hosv), "lower": lower, "upper": upper,
                    "exact": bool(lowers and uppers and lower == upper)})
    return pd.DataFrame(out, columns=["hosv", "lower", "upper", "exact"])


def _drawn_optimum(optimum: pd.DataFrame | None) -> pd.DataFrame | None:
    """The lines of Fig. 9 (i): the optimum where exact, else the proven lower bound (and the upper one)."""
    if optimum is None or optimum.empty:
        return None
    lines = []
    for r in optimum.itertuples(index=False):
        if r.exact:
            lines.append({"hosv": r.hosv, "steps": r.lower, "kind": "exact"})
            continue
        if not math.isnan(r.lower):
            lines.append({"hosv": r.hosv, "steps": r.lower, "kind": "lower"})
        if not math.isnan(r.upper):
            lines.append({"hosv": r.hosv, "steps": r.upper, "kind": "upper"})
    return pd.DataFrame(lines, columns=["hosv", "steps", "kind"])


# -- tables -----------------------------------------------------------------------------------------------


def summary_frame(data: BaselinesData) -> pd.DataFrame:
    """:func:`summarize` per method or baseline x HOSVs, plus the mean steps of completed iterations and the
    optimum with ``steps_mean`` (the solution after learning) as a ratio to it."""
    table = summarize(data.runs)
    order = {m: i for i, m in enumerate(ARMS)}
    table = table.sort_values(["method", "hosv"], key=lambda s: s.map(order) if s.name == "method" else s)
    table = table.reset_index(drop=True)
    done = data.iterations[data.iterations["outcome"] == Outcome.COMPLETE.value]
    done = done.merge(data.runs[["id", "method", "hosv"]], left_on="run_id", right_on="id")
    completed = done.groupby(["method", "hosv"])["steps"].mean()
    table["completed_steps_mean"] = [completed.get((m, h), math.nan) for m, h in zip(table["method"], table["hosv"])]
    optimum = data.optimum
    bounds = {} if optimum is None else {int(r.hosv): r for r in optimum.itertuples(index=False)}
    lower = [bounds[h].lower if h in bounds else math.nan for h in table["hosv"]]
    upper = [bounds[h].upper if h in bounds else math.nan for h in table["hosv"]]
    table["optimum_lower"], table["optimum_upper"] = lower, upper
    table["optimum_exact"] = [bool(bounds[h].exact) if h in bounds else False for h in table["hosv"]]
    # steps / optimum: exact when the optimum is; else steps / upper <= ratio <= steps / lower
    table["steps_ratio_min"] = table["steps_mean"] / table["optimum_upper"]
    table["steps_ratio_max"] = table["steps_mean"] / table["optimum_lower"]
    table["best_ratio_max"] = table["best_steps_mean"] / table["optimum_lower"]
    return table


def _wins(mine: pd.Series, other: pd.Series) -> tuple[str, str]:
    """Who is better in one team size, and on what: converged runs, then (both converged) mean steps after
    learning, then the completion rate of iterations. ``("method" | "baseline" | "tie", reason)``."""
    if mine.converged != other.converged:
        return ("method" if mine.converged > other.converged else "baseline"), "converged runs"
    if mine.converged > 0 and mine.steps_mean != other.steps_mean:
        return ("method" if mine.steps_mean < other.steps_mean else "baseline"), "steps after learning"
    if mine.completion_rate != other.completion_rate:
        return ("method" if mine.completion_rate > other.completion_rate else "baseline"), "completion rate"
    return "tie", "equal"


def comparison_frame(summary: pd.DataFrame) -> pd.DataFrame:
    """Every method (a)-(e) against each baseline present, per team size: both sides' numbers and the winner."""
    rows = []
    cells = {(r.method, int(r.hosv)): r for r in summary.itertuples(index=False)}
    for baseline in figures.BASELINES:
        for method in METHODS:
            for hosv in sorted({int(h) for h in summary["hosv"]}):
                mine, other = cells.get((method, hosv)), cells.get((baseline, hosv))
                if mine is None or other is None:
                    continue
                winner, reason = _wins(mine, other)
                rows.append({"method": method, "baseline": baseline, "hosv": hosv,
                             "method_converged": mine.converged, "baseline_converged": other.converged,
                             "runs": mine.runs, "method_steps": mine.steps_mean, "baseline_steps": other.steps_mean,
                             "method_iterations": mine.iterations_mean,
                             "baseline_iterations": other.iterations_mean,
                             "method_completion": mine.completion_rate,
                             "baseline_completion": other.completion_rate,
                             "winner": winner, "decided_by": reason})
    return pd.DataFrame(rows, columns=["method", "baseline", "hosv", "method_converged", "baseline_converged", "runs",
                                       "method_steps", "baseline_steps", "method_iterations", "baseline_iterations",
                                       "method_completion", "baseline_completion", "winner", "decided_by"])


# -- words ------------------------------------------------------------------------------------------------


def _num(value: float, digits: int = 1) -> str:
    return "—" if value is None or pd.isna(value) else f"{value:.{digits}f}"


def _pm(mean: float, std: float) -> str:
    return "—" if pd.isna(mean) else (f"{mean:.1f}" if pd.isna(std) else f"{mean:.1f} ± {std:.1f}")


def _ratio(r: Any) -> str:
    if pd.isna(r.steps_mean) or (pd.isna(r.optimum_lower) and pd.isna(r.optimum_upper)):
        return "—"
    if r.optimum_exact:
        return f"{r.steps_ratio_max:.2f}"
    low = "" if pd.isna(r.steps_ratio_min) else f"{r.steps_ratio_min:.2f} ≤ "
    high = "" if pd.isna(r.steps_ratio_max) else f" ≤ {r.steps_ratio_max:.2f}"
    return f"{low}ratio{high}"


def _optimum_text(r: Any) -> str:
    if pd.isna(r.optimum_lower) and pd.isna(r.optimum_upper):
        return "—"
    if r.optimum_exact:
        return f"{r.optimum_lower:g}"
    return f"[{_num(r.optimum_lower, 0)}, {_num(r.optimum_upper, 0)}]"


def summary_markdown(summary: pd.DataFrame) -> str:
    """The summary as Markdown: per method or baseline x HOSVs, with the optimum and the ratio to it."""
    lines = ["| method | HOSVs | converged | steps after learning | iterations until learning | "
             "completion rate | steps of completed iterations | best steps | optimum | steps / optimum |",
             "|" + "---|" * 10]
    for r in summary.itertuples(index=False):
        lines.append(f"| {figures.LABELS[r.method]} | {r.hosv} | {r.converged}/{r.runs} | "
                     f"{_pm(r.steps_mean, r.steps_std)} | {_pm(r.iterations_mean, r.iterations_std)} | "
                     f"{_num(100 * r.completion_rate)} % | {_num(r.completed_steps_mean)} | "
                     f"{_num(r.best_steps_mean)} | {_optimum_text(r)} | {_ratio(r)} |")
    return "\n".join(lines) + "\n"


def verdict_lines(summary: pd.DataFrame, comparison: pd.DataFrame) -> list[str]:
    """Do (a)-(e) beat untrained play and Q-learning? Counted per team size from :func:`comparison_frame`.

    A method *beats* a baseline in a cell when it converges in more runs, or in as many (some) with fewer steps
    after learning: it learns a solution more often or a better one. Where neither converges, the cell only
    says which completes more of its iterations; those cells are counted apart, with the size of the gap."""
    sizes = sorted({int(h) for h in summary["hosv"]})
    methods = [m for m in METHODS if m in set(summary["method"])]
    named = _methods_text(methods)
    lines = [f"Each method {named} is compared with each baseline at each of the {len(sizes)} team sizes "
             "(`comparison.csv`): a method *beats* a baseline in a cell when it converges in more runs, or in as "
             "many (and some) with fewer steps after learning; where neither converges the cell says only which "
             "completes more of its iterations.", ""]
    for baseline in figures.BASELINES:
        part = comparison[comparison["baseline"] == baseline]
        if part.empty:
            continue
        label = figures.LABELS[baseline]
        solved = part["decided_by"].isin(["converged runs", "steps after learning"])
        better, worse = part[solved & (part["winner"] == "method")], part[solved & (part["winner"] == "baseline")]
        rest = part[~solved]
        total = len(part)
        if len(better) == total:
            answer = f"**Yes: {named} beat {label}** in every one of the {total} method × team-size cells."
        elif better.empty:
            answer = f"**No: {named} beat {label} in none** of the {total} method × team-size cells."
        else:
            answer = f"**Only in {len(better)} of the {total} method × team-size cells** ({_cells(better)})."
        text = f"* Against {label}: {answer}"
        if not worse.empty:
            text += f" {label} beats them in {len(worse)} ({_cells(worse)})."
        if not rest.empty:
            gap = 100 * (rest["method_completion"] - rest["baseline_completion"])
            more, fewer = int((gap > 0).sum()), int((gap < 0).sum())
            text += (f" In the other {len(rest)} cells neither converges; there {named} complete more of their "
                     f"iterations in {more} and fewer in {fewer} (by {gap.min():+.1f} to {gap.max():+.1f} "
                     "percentage points).")
        lines.append(text)
        mine = summary[summary["method"] == baseline]
        lines.append(f"  {label}: converged runs {int(mine['converged'].sum())} of {int(mine['runs'].sum())}; "
                     f"completion rate {_num(100 * mine['completed_iterations'].sum() / mine['iterations_total'].sum())} %"
                     f" of its iterations; mean steps after learning over its converged runs "
                     f"{_num(_weighted(mine, 'steps_mean'))}, iterations until learning "
                     f"{_num(_weighted(mine, 'iterations_mean'))}.")
    trained = summary[summary["method"].isin(METHODS)]
    lines.append(f"* Methods {named} together: converged runs {int(trained['converged'].sum())} of "
                 f"{int(trained['runs'].sum())}; completion rate "
                 f"{_num(100 * trained['completed_iterations'].sum() / trained['iterations_total'].sum())} %.")
    return lines


def _cells(part: pd.DataFrame) -> str:
    """``(a) at 7, 10 HOSVs; (c) at 5 HOSVs``."""
    return "; ".join(f"({m}) at {', '.join(str(int(h)) for h in sorted(group['hosv']))} HOSVs"
                     for m, group in part.groupby("method", sort=True))


def _methods_text(methods: list[str]) -> str:
    """``(a)–(e)`` for all five methods, else the list: ``(a), (c), (e)``."""
    return "(a)–(e)" if tuple(methods) == METHODS else ", ".join(f"({m})" for m in methods)


def _weighted(part: pd.DataFrame, column: str) -> float:
    """The mean of a per-cell mean over the cells' converged runs (weights: converged runs)."""
    weights = part["converged"].astype(float)
    values = part[column]
    keep = weights > 0
    return float((values[keep] * weights[keep]).sum() / weights[keep].sum()) if keep.any() else math.nan


def optimum_lines(data: BaselinesData, summary: pd.DataFrame) -> list[str]:
    if data.optimum is None or data.optimum.empty:
        return [f"**{NO_OPTIMUM}.** Fig. 9 (i) then has no optimum line and the ratio column is empty."]
    sizes = sorted({int(h) for h in summary["hosv"]})
    known = {int(h) for h in data.optimum["hosv"]}
    exact = sorted(int(r.hosv) for r in data.optimum.itertuples(index=False) if r.exact)
    lines = [f"Optimum (global information, perfect coordination; table `optima`, geometry "
             f"`{data.base.get('truss.geometry', 'warren')}`): exact for {', '.join(map(str, exact)) or 'no'} HOSVs, "
             "bounds for " + (", ".join(str(h) for h in sorted(known - set(exact))) or "none") + "."]
    missing = [h for h in sizes if h not in known]
    if missing:
        lines.append(f"No optimum stored for {', '.join(map(str, missing))} HOSVs ({NO_OPTIMUM}).")
    best = summary[summary["optimum_exact"] & summary["steps_mean"].notna()]
    if not best.empty:
        closest = best.loc[best["steps_ratio_max"].idxmin()]
        lines.append(f"Closest to the optimum after learning: {figures.LABELS[closest['method']]} at "
                     f"{int(closest['hosv'])} HOSVs, {closest['steps_ratio_max']:.2f} × the optimum.")
    bounded = summary[~summary["optimum_exact"] & summary["steps_ratio_max"].notna()]
    if not bounded.empty:
        closest = bounded.loc[bounded["steps_ratio_max"].idxmin()]
        low = closest["steps_ratio_min"]
        lines.append(f"Closest to the optimum after learning where it is bounded only: "
                     f"{figures.LABELS[closest['method']]} at {int(closest['hosv'])} HOSVs, "
                     + (f"{low:.2f}–" if not pd.isna(low) else "at most ")
                     + f"{closest['steps_ratio_max']:.2f} × the optimum (steps after learning over the best "
                     "schedule found, and over the proven lower bound).")
    return lines


def _optimum_commands(data: BaselinesData) -> list[str]:
    """The commands that stored the optimum rows this report read (one per team size)."""
    if data.optimum is None or data.optimum.empty or "time_limit" not in data.optimum:
        return []
    geometry = data.base.get("truss.geometry", "warren")
    return [f"truss-des optimum --hosv {int(r.hosv)} --geometry {geometry} --time-limit {r.time_limit:g} "
            "--db baselines.db" for r in data.optimum.itertuples(index=False)]


def readme_text(data: BaselinesData, summary: pd.DataFrame, comparison: pd.DataFrame, out_name: str) -> str:
    runs = data.runs
    counts = runs.groupby("method").size()
    lines = ["# Baselines: methods (a)–(e) against untrained play, Q-learning and the optimum", "",
             "The paper's §5.2.2 lists \"a comparison with other methods\" as open. This directory compares, in "
             "one world (below), profit sharing with "
             "methods (a)–(e) against two baselines — untrained play (`learning.learner = \"none\"`: roulette "
             "at the initial strengths, nothing learned) and independent tabular Q-learning "
             "(`learning.learner = \"q-learning\"`, docs/model.md open choice 13: one Q value per rule, "
             "ε-greedy) — and, when it is stored, the optimum with global information.", "",
             _world_text(data.base), "",
             *provenance_lines(_Provenance(runs)), "",
             f"Sweep {data.sweep_id} {data.sweep_name!r}: {len(runs)} finished runs ("
             + ", ".join(f"{figures.LABELS[m]} {int(counts.get(m, 0))}" for m in ARMS if m in counts) + ")"
             + (f"; not finished, left out: {', '.join(f'{n} {s}' for s, n in sorted(data.skipped.items()))}"
                if data.skipped else "") + ".", "",
             "## How it was made", "", "```sh",
             f"truss-des sweep --config results/{out_name}/configs/{data.sweep_name}.toml --db baselines.db --workers 2",
             *_optimum_commands(data),
             f"truss-des report --db baselines.db --out results/{out_name} --study baselines",
             "```", "",
             "The database is not committed; the sweep resumes after an interruption (stored runs are reused). "
             + _preset_text(data), "",
             "## Verdict", "", *verdict_lines(summary, comparison), "", *optimum_lines(data, summary), "",
             "## Fig. 9 with the baselines", "", "![Fig. 9](fig9.png)", "",
             "Bars: mean over the converged runs (5 consecutive completed iterations with identical steps within "
             f"{int(data.base.get('convergence.max_iterations', 1000))} iterations); a cross: no run of that "
             "method converged at that team size (`u`: untrained play, `Q`: Q-learning).", "",
             "## Per method and team size", "", summary_markdown(summary), "",
             "Learning curves: [learning_curves.png](learning_curves.png). Every number: `summary.csv`, "
             "`comparison.csv`.", ""]
    return "\n".join(lines)


def _preset_text(data: BaselinesData) -> str:
    """How the stored sweep relates to the shipped preset ``baselines``."""
    from truss_des.sweep.grid import build_spec, load_preset

    preset = build_spec(load_preset(STUDY)).to_dict()
    mine = {"grid": data.spec.get("grid", {}), "cases": data.spec.get("cases", []), "seeds": data.spec.get("seeds")}
    theirs = {"grid": preset.get("grid", {}), "cases": preset.get("cases", []), "seeds": preset.get("seeds")}
    if mine == theirs:
        return f"The sweep file is the preset: `truss-des sweep --preset {STUDY}` plans the same runs."
    differs = [f"`{k} = {json.dumps(v)}`" for k, v in mine["grid"].items() if theirs["grid"].get(k) != v]
    differs += [f"`seeds = {mine['seeds']}`"] if mine["seeds"] != theirs["seeds"] else []
    differs += ["other cases"] if mine["cases"] != theirs["cases"] else []
    return (f"The sweep is the shipped preset `{STUDY}` ({STUDY}.toml: "
            f"`hosv = {json.dumps(theirs['grid'].get('hosv'))}`, `seeds = {theirs['seeds']}`) with "
            + ", ".join(differs or ["other settings"]) + "; the preset's other runs are not in these results.")


def _world_text(base: Mapping[str, Any]) -> str:
    """The shared configuration: the truss size, and every field that is not at its default."""
    defaults = flatten(Config().to_dict())
    triangles = int(base.get("truss.triangles", defaults["truss.triangles"]))
    changed = [f"`{k} = {json.dumps(v)}`" for k, v in sorted(base.items())
               if k in defaults and v != defaults[k]]
    return (f"The world: {2 * triangles + 1} beams ({base.get('truss.geometry', 'warren')} truss of {triangles} "
            f"triangles); every other field shared by all runs is " + ("at its default (docs/model.md)" if not changed
                                                                       else "at its default but " + ", ".join(changed))
            + ". Bars differ only in `learning.learner` and `learning.method` (ignored by the baselines).")


@dataclass(frozen=True)
class _Provenance:
    """What :func:`truss_des.report.study.provenance_lines` reads: the runs."""

    runs: pd.DataFrame


# -- writing ----------------------------------------------------------------------------------------------


def _title(data: BaselinesData) -> str:
    return (f"Fig. 9 with baselines: sweep {data.sweep_name!r}, {len(data.runs)} runs\n"
            f"converged = {data.base.get('convergence.window')} consecutive completed iterations with identical "
            f"steps, budget {data.base.get('convergence.max_iterations')} iterations")


def _trace_level(runs: pd.DataFrame) -> str:
    """The level the runs were stored at, when they share one (else "full", the default)."""
    from truss_des.trace import stored_level

    if "trace_level" not in runs:
        return "full"
    levels = {stored_level(None if pd.isna(v) else v) for v in runs["trace_level"]}
    return levels.pop() if len(levels) == 1 else "full"


def _write_text(path: Path, text: str) -> Path:
    with path.open("w", encoding="utf-8", newline="\n") as handle:
        handle.write(text)
    return path


def write_baselines(url: Target, out: str | Path, *, sweep_id: int | None = None,
                    curve_window: int = 25) -> BaselinesReport:
    """Read and check everything, then write every file of :data:`FILES` into ``out``."""
    from truss_des.report.report import prepare_output

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ReportError(f"--out {out} is a file, not a directory")
    data = load_baselines(url, sweep_id)
    summary = summary_frame(data)
    comparison = comparison_frame(summary)
    out = prepare_output(out)
    files: list[Path] = []
    try:
        fig = figures.fig9(summary, data.runs, _title(data), optimum=_drawn_optimum(data.optimum))
        files += figures.save(fig, out / "fig9")
        curves = figures.curves(data.runs, data.iterations, curve_window)
        files += figures.save(figures.learning_curves(curves, curve_window), out / "learning_curves")
        summary.to_csv(out / "summary.csv", index=False, float_format="%.6g", lineterminator="\n")
        files.append(out / "summary.csv")
        files.append(_write_text(out / "summary.md", "# Summary per method or baseline × HOSVs\n\n"
                                 + summary_markdown(summary)))
        comparison.to_csv(out / "comparison.csv", index=False, float_format="%.6g", lineterminator="\n")
        files.append(out / "comparison.csv")
        files.append(_write_text(out / "README.md", readme_text(data, summary, comparison, out.name)))
        (out / "configs").mkdir(exist_ok=True)
        sweep_file = spec_toml(str(data.sweep_name), data.spec, int(data.sweep_id), _trace_level(data.runs))
        files.append(_write_text(out / "configs" / f"{data.sweep_name}.toml",
                                 sweep_file.replace("--study reproduction", "--study baselines")))
    except OSError as exc:
        raise ReportError(f"cannot write the report into {out}: {exc.strerror or exc}") from None
    return BaselinesReport(data, summary, comparison, files)

