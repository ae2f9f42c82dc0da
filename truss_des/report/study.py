"""``truss-des report --study reproduction``: the four claims of Fig. 9 over a factorial of readings.

The reproduction preset (``truss_des/presets/reproduction.toml``) crosses binary *readings* of what the
paper leaves open with the methods, untrained play, team sizes and seeds. This module turns its stored
runs into ``results/reproduction/``:

* ``configurations.csv`` — one row per configuration (one combination of reading values) x method x
  HOSVs: completion % of iterations, converged runs under the strict (stored) and the tolerant
  (post hoc) criterion, mean iterations and learned steps, and the completion % of untrained play in
  the same cell (same HOSVs, same values of the readings untrained play is crossed with);
* ``claims.csv`` — one row per configuration: each claim's verdict, strict and tolerant;
* ``effects.csv`` — how often flipping one reading flips each claim, and the two-way interactions
  (:mod:`truss_des.report.effects`);
* ``claims_map.png`` / ``.svg`` — configurations x claims; ``README.md`` — the verdict in words, computed
  from those numbers; ``configs/NAME.toml`` — the stored sweep as a sweep file; ``run.sh`` — the commands.

Nothing here knows the readings by name. A reading is any configuration field that takes more than one
value among the trained runs of the sweep (method, HOSVs and seed excepted), read from each run's stored
configuration JSON, so fields added by later versions (``learning.positive_on``, ``truss.geometry``, ...)
are readings as soon as a sweep varies them. Untrained play is ``learning.learner = "none"`` (a run
without that field learned with profit sharing).

The claims are those of :mod:`truss_des.report.claims`, decided per configuration from
:func:`truss_des.report.summary.summarize`; the tolerant criterion is re-decided from the stored
iterations with :func:`truss_des.report.summary.post_hoc_convergence`, and runs that had stopped before it
could decide are re-simulated (:func:`truss_des.report.sensitivity.resolve_censored`, checked against the
stored iterations). A claim whose methods are not all in the sweep is ``not tested`` instead of counted
as failing, so a small sweep does not report a claim as refuted that it never looked at.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from truss_des.config import MODEL_REVISION, ConfigError, build_config
from truss_des.db import loaders
from truss_des.db.database import Database, Target
from truss_des.report import claims as claim_checks
from truss_des.report import effects as effect_tables
from truss_des.report import figures
from truss_des.report import sweeps as stored_sweeps
from truss_des.report.effects import NOT_TESTED
from truss_des.report.summary import ReportError, Selection, flatten, post_hoc_convergence, summarize
from truss_des.trace import stored_level

STUDIES = ("reproduction", "failsafe")  # failsafe: truss_des.report.failsafe (issue 15)
SWEEP_PREFIX = "reproduction"  # the presets reproduction and reproduction-smoke
UNTRAINED, DEFAULT_LEARNER = "none", "profit-sharing"
NOT_READINGS = ("seed", "hosv", "learning.method")
CRITERIA = ("strict", "tolerant")
TOLERANT = (10, 0.2)  # the tolerant criterion of results/sensitivity: 10 completed iterations within 20 %
CLAIM_METHODS = claim_checks.CLAIM_METHODS  # without a run of each of a claim's methods it is not tested
SHORT_CLAIMS = {1: "(a), (b) never escape", 2: "(c)–(e) complete", 3: "(d), (e) < ½ iter. of (c)",
                4: "(e) fewest steps & iter."}
COLORS = {claim_checks.REPRODUCED: "#4daf4a", claim_checks.PARTLY: "#fdd04a",
          claim_checks.NOT_REPRODUCED: "#e8705f", NOT_TESTED: "#d9d9d9"}
CHUNK = 200  # runs whose iterations are read at once


@dataclass(frozen=True)
class StudyData:
    """The finished runs of one study sweep, with their readings and both convergence criteria."""

    sweep_id: int
    sweep_name: str
    spec: dict[str, Any]
    runs: pd.DataFrame  # one row per finished run; strict columns as stored, *_tolerant re-decided
    readings: tuple[str, ...]
    felt: tuple[str, ...]  # readings untrained play is crossed with
    order: dict[str, list[Any]]
    window: int
    tolerance: float
    skipped: dict[str, int] = field(default_factory=dict)
    replayed: int = 0
    db_bytes: int | None = None
    frozen_recorded: bool = False  # the database has runs.frozen_at (later versions)
    trace: str = "full"  # the trace level its runs were stored at (truss_des.trace), when they share one

    @property
    def trained(self) -> pd.DataFrame:
        return self.runs[self.runs["trained"]]

    @property
    def untrained(self) -> pd.DataFrame:
        return self.runs[~self.runs["trained"]]


@dataclass(frozen=True)
class StudyReport:
    data: StudyData
    configurations: pd.DataFrame
    claims: pd.DataFrame
    effects: pd.DataFrame
    files: list[Path]


# -- reading the database -------------------------------------------------------------------------

def choose_sweep(url: Target, sweep_id: int | None) -> tuple[int, str, dict[str, Any]]:
    """The study's sweep: ``sweep_id``, or the only sweep whose name starts with ``reproduction``."""
    sweeps = loaders.load_sweeps(url)
    if sweep_id is not None:
        return stored_sweeps.chosen(stored_sweeps.sweep_by_id(sweeps, sweep_id))
    found = sweeps[sweeps["name"].astype(str).str.startswith(SWEEP_PREFIX)]
    if found.empty:
        raise ReportError(f"the database holds no reproduction sweep (sweeps: {stored_sweeps.listing(sweeps)}); run "
                          "`truss-des sweep --preset reproduction --db DB` first, or name a sweep with --sweep ID")
    if len(found) > 1:
        raise ReportError(f"the database holds {len(found)} reproduction sweeps; choose one with --sweep ID "
                          f"(sweeps: {stored_sweeps.listing(sweeps)})")
    return stored_sweeps.chosen(found.iloc[0])


def spec_order(spec: Mapping[str, Any]) -> dict[str, list[Any]]:
    """The order each varied field's values are listed in the sweep (grid, then cases)."""
    order: dict[str, list[Any]] = {}
    for table in [spec.get("grid", {}), *spec.get("cases", [])]:
        for dotted, values in table.items():
            order.setdefault(dotted, [])
            order[dotted] += [v for v in values if v not in order[dotted]]
    return order


def _varying(flats: Sequence[Mapping[str, Any]]) -> list[str]:
    keys = list(dict.fromkeys(k for flat in flats for k in flat))
    return [k for k in keys if k not in NOT_READINGS
            and len({json.dumps(flat.get(k), sort_keys=True) for flat in flats}) > 1]


def _label(flat: Mapping[str, Any]) -> str:
    learner = flat.get("learning.learner", DEFAULT_LEARNER)
    return "untrained" if learner == UNTRAINED else str(flat.get("learning.method"))


def load_study(url: Target, sweep_id: int | None = None, window: int = TOLERANT[0],
               tolerance: float = TOLERANT[1], progress: Callable[[str], None] | None = None) -> StudyData:
    """Read the study sweep and re-decide convergence under the tolerant criterion; write nothing."""
    url = Database.of(url)  # resolved once; the loaders take the value as it is
    if window < 1 or not 0 <= tolerance <= 1:
        raise ReportError(f"convergence window must be >= 1 and tolerance in [0, 1] (got {window}, {tolerance})")
    chosen, name, spec = choose_sweep(url, sweep_id)
    finished = stored_sweeps.finished_runs(url, chosen, name, spec)
    runs, flats, skipped = finished.runs, finished.flats, finished.skipped
    runs["method"] = [_label(flat) for flat in flats]
    runs["trained"] = runs["method"] != "untrained"
    trained_flats = [f for f, t in zip(flats, runs["trained"]) if t]
    if not trained_flats:
        raise ReportError(f"sweep {chosen} {name!r} holds only untrained runs; the claims need learning runs")
    order = spec_order(spec)
    varying = _varying(trained_flats)
    readings = tuple(sorted(varying, key=lambda k: (list(order).index(k) if k in order else len(order), k)))
    untrained_flats = [f for f, t in zip(flats, runs["trained"]) if not t]
    felt = tuple(r for r in readings if r in set(_varying(untrained_flats))) if untrained_flats else ()
    for reading in readings:
        runs[reading] = [flat.get(reading) for flat in flats]
    frozen_recorded = "frozen_at" in runs
    if not frozen_recorded:
        runs["frozen_at"] = math.nan  # a column of later versions; absent = not recorded
    runs = runs.sort_values(["hosv", "seed", "id"], kind="stable").reset_index(drop=True)
    runs, replayed = _tolerant(url, runs, window, tolerance, progress)
    path = url.sqlite_path
    size = path.stat().st_size if path is not None and path.exists() else None
    levels = {stored_level(None if pd.isna(v) else v) for v in runs["trace_level"]} if "trace_level" in runs else set()
    trace = levels.pop() if len(levels) == 1 else "full"
    return StudyData(chosen, name, spec, runs, readings, felt,
                     effect_tables.value_order(runs[runs["trained"]], readings, order), window, tolerance,
                     skipped, replayed, size, frozen_recorded, trace)


def _tolerant(url, runs: pd.DataFrame, window: int, tolerance: float,
              progress: Callable[[str], None] | None) -> tuple[pd.DataFrame, int]:
    """``converged_tolerant``, ``convergence_iteration_tolerant``, ``learned_steps_tolerant`` of the trained runs."""
    from truss_des.report.sensitivity import resolve_censored  # the replay of runs cut short by the stored criterion

    columns = {"converged": "converged_tolerant", "convergence_iteration": "convergence_iteration_tolerant",
               "learned_steps": "learned_steps_tolerant"}
    trained = runs[runs["trained"]]
    parts, replayed = [], 0
    for start in range(0, len(trained), CHUNK):
        chunk = trained.iloc[start:start + CHUNK]
        iterations = loaders.load_iterations(url, run_id=[int(i) for i in chunk["id"]])
        selection = Selection(runs=chunk, iterations=iterations[["run_id", "number", "outcome", "steps"]])
        selection = post_hoc_convergence(selection, window, tolerance)
        censored = int(selection.runs["censored"].sum())
        if censored and progress is not None:
            progress(f"re-simulating {censored} runs that stopped before the tolerant criterion could decide")
        selection, count = resolve_censored(selection, window, tolerance)
        replayed += count
        parts.append(selection.runs[["id", *columns]].rename(columns=columns))
    decided = pd.concat(parts) if parts else pd.DataFrame(columns=["id", *columns.values()])
    merged = runs.merge(decided, on="id", how="left")
    merged["converged_tolerant"] = merged["converged_tolerant"].astype("boolean")
    return merged, replayed


# -- the tables -----------------------------------------------------------------------------------

def configurations(data: StudyData) -> list[tuple[Any, ...]]:
    """Every configuration present among the trained runs, in the sweep's order of reading values."""
    present = {tuple(row) for row in data.trained[list(data.readings)].itertuples(index=False, name=None)}
    rank = {r: {v: i for i, v in enumerate(data.order[r])} for r in data.readings}
    return sorted(present, key=lambda key: tuple(rank[r][v] for r, v in zip(data.readings, key)))


def config_names(data: StudyData) -> dict[tuple[Any, ...], str]:
    keys = configurations(data)
    width = len(str(len(keys)))
    return {key: f"C{index:0{width}d}" for index, key in enumerate(keys, start=1)}


def _members(frame: pd.DataFrame, readings: Sequence[str], key: Sequence[Any]) -> pd.DataFrame:
    mask = pd.Series(True, index=frame.index)
    for reading, value in zip(readings, key):
        mask &= frame[reading].map(lambda v, value=value: v == value)
    return frame[mask]


def _tolerant_runs(runs: pd.DataFrame) -> pd.DataFrame:
    return runs.assign(converged=runs["converged_tolerant"].fillna(False).astype(bool),
                       convergence_iteration=runs["convergence_iteration_tolerant"],
                       learned_steps=runs["learned_steps_tolerant"])


def _summaries(runs: pd.DataFrame) -> dict[str, pd.DataFrame]:
    return {"strict": summarize(runs), "tolerant": summarize(_tolerant_runs(runs))}


def _pct(completed: float, total: float) -> float:
    return 100.0 * completed / total if total else math.nan


def configurations_frame(data: StudyData) -> pd.DataFrame:
    """``configurations.csv``: one row per configuration x method x HOSVs."""
    names = config_names(data)
    rows = []
    for key, name in names.items():
        runs = _members(data.trained, data.readings, key)
        tables = _summaries(runs)
        tolerant = tables["tolerant"].set_index(["method", "hosv"])
        for r in tables["strict"].itertuples(index=False):
            t = tolerant.loc[(r.method, r.hosv)]
            cell = runs[(runs["method"] == r.method) & (runs["hosv"] == r.hosv)]
            felt = [data.readings.index(f) for f in data.felt]
            untrained = _members(data.untrained[data.untrained["hosv"] == r.hosv], data.felt, [key[i] for i in felt])
            frozen = cell["frozen_at"]
            rows.append({
                "configuration": name, **dict(zip(data.readings, key)), "method": r.method, "hosv": r.hosv,
                "runs": r.runs, "completion_pct": 100.0 * r.completion_rate,
                "converged_strict": r.converged, "converged_tolerant": int(t.converged),
                "iterations_mean": r.iterations_mean, "steps_mean": r.steps_mean,
                "iterations_mean_tolerant": t.iterations_mean, "steps_mean_tolerant": t.steps_mean,
                "frozen_runs": int(frozen.notna().sum()) if data.frozen_recorded else math.nan,
                "untrained_runs": len(untrained),
                "untrained_completion_pct": _pct(untrained["completed_iterations"].sum(),
                                                 untrained["iterations"].sum()),
            })
    return pd.DataFrame(rows)


def _tested(number: int, table: pd.DataFrame) -> bool:
    present = set(table.loc[table["runs"] > 0, "method"])
    return all(m in present for m in CLAIM_METHODS[number])


def claims_frame(data: StudyData) -> pd.DataFrame:
    """``claims.csv``: one row per configuration, each claim's verdict and cells under both criteria."""
    rows = []
    for key, name in config_names(data).items():
        runs = _members(data.trained, data.readings, key)
        row: dict[str, Any] = {"configuration": name, **dict(zip(data.readings, key)), "runs": len(runs)}
        for criterion, table in _summaries(runs).items():
            for result in claim_checks.evaluate(table):
                tested = _tested(result.number, table)
                prefix = f"claim{result.number}_{criterion}"
                row[prefix] = result.verdict if tested else NOT_TESTED
                row[f"{prefix}_cells"] = f"{result.holding}/{len(result.cells)}" if tested else ""
                if result.number == 1:
                    row[f"{prefix}_vacuous"] = bool(result.note) and tested
        rows.append(row)
    return pd.DataFrame(rows)


def outcome_columns() -> list[str]:
    return [f"claim{n}_{c}" for c in CRITERIA for n in range(1, 5)]


def effects_frame(data: StudyData, claims: pd.DataFrame) -> pd.DataFrame:
    """``effects.csv``: rows of kind ``alone`` (one reading flipped) and ``pair`` (two readings)."""
    outcomes = outcome_columns()
    main = effect_tables.main_effects(claims, data.readings, outcomes, data.order)
    pairs = effect_tables.interactions(claims, data.readings, outcomes, data.order)
    frames = [main.assign(kind="alone"), pairs.assign(kind="pair")]
    table = pd.concat(frames, ignore_index=True)
    split = table["outcome"].str.extract(r"claim(\d)_(\w+)")
    table["claim"], table["criterion"] = split[0].astype(int), split[1]
    columns = ["kind", "reading", "other", "values", "claim", "criterion", "pairs", "flips", "up", "down",
               "squares", "interacting", "joint_only", "joint_at"]
    table = table.reindex(columns=columns)
    for column in ("pairs", "flips", "up", "down", "squares", "interacting", "joint_only"):
        table[column] = table[column].astype("Int64")
    return table.sort_values(["kind", "criterion", "claim"], key=_kind_order, kind="stable").reset_index(drop=True)


def _kind_order(column: pd.Series) -> pd.Series:
    if column.name == "kind":
        return column.map({"alone": 0, "pair": 1})
    if column.name == "criterion":
        return column.map({c: i for i, c in enumerate(CRITERIA)})
    return column


# -- the heat map -----------------------------------------------------------------------------------

def _short(dotted: str) -> str:
    return dotted.rsplit(".", 1)[-1]


def claims_map(data: StudyData, claims: pd.DataFrame) -> Figure:
    """Configurations (rows) x claims, strict then tolerant (columns), coloured by verdict; at the left,
    each configuration's reading values. Cell text: cells holding / checked (``claims.py``)."""
    readings = list(data.readings)
    k, n = len(readings), len(claims)
    gap = 0.35
    with matplotlib.rc_context(figures.RC):
        fig = Figure(figsize=(1.15 * k + 0.95 * 8 + 1.6, 0.26 * n + 2.3), layout="constrained")
        ax = fig.subplots()
        shades = ("#f4f4f4", "#d8e3ef", "#b9cde3", "#9ab7d8")
        for i, row in enumerate(claims.to_dict("records")):
            for j, reading in enumerate(readings):
                value = row[reading]
                shade = shades[data.order[reading].index(value) % len(shades)] if value in data.order[reading] \
                    else "white"
                ax.add_patch(Rectangle((j * 1.2, i), 1.2, 1, facecolor=shade, edgecolor="white", linewidth=1))
                ax.text(j * 1.2 + 0.6, i + 0.5, str(value), ha="center", va="center", fontsize=7)
            for c, criterion in enumerate(CRITERIA):
                for number in range(1, 5):
                    x = k * 1.2 + gap + c * (4 + gap) + number - 1
                    verdict = row[f"claim{number}_{criterion}"]
                    ax.add_patch(Rectangle((x, i), 1, 1, facecolor=COLORS[verdict], edgecolor="white", linewidth=1))
                    text = row[f"claim{number}_{criterion}_cells"] or "n/t"
                    ax.text(x + 0.5, i + 0.5, text, ha="center", va="center", fontsize=7)
        width = k * 1.2 + gap + 2 * 4 + gap
        ax.set_xlim(0, width)
        ax.set_ylim(n, 0)
        ticks = [j * 1.2 + 0.6 for j in range(k)]
        labels = [_short(r).replace("_", " ") for r in readings]
        for c, criterion in enumerate(CRITERIA):
            left = k * 1.2 + gap + c * (4 + gap)
            ticks += [left + number - 0.5 for number in range(1, 5)]
            labels += [f"{number}. {SHORT_CLAIMS[number]}" for number in range(1, 5)]
            title = "strict criterion (as stored)" if criterion == "strict" else \
                f"tolerant criterion ({data.window} within {100 * data.tolerance:g} %)"
            ax.text(left + 2, n + 0.25, title, ha="center", va="top", fontsize=8, fontweight="bold", clip_on=False)
        ax.text(k * 0.6, n + 0.25, "readings", ha="center", va="top", fontsize=8, fontweight="bold", clip_on=False)
        ax.set_xticks(ticks, labels, fontsize=7.5, rotation=30, ha="left", rotation_mode="anchor")
        ax.xaxis.tick_top()
        ax.set_yticks([i + 0.5 for i in range(n)], list(claims["configuration"]), fontsize=7)
        ax.tick_params(length=0)
        for side in ax.spines.values():
            side.set_visible(False)
        handles = [Rectangle((0, 0), 1, 1, facecolor=color, label=verdict) for verdict, color in COLORS.items()]
        fig.legend(handles=handles, loc="outside lower center", ncol=4, frameon=False, fontsize=8)
        fig.suptitle(f"Claims of Fig. 9 in each configuration of sweep {data.sweep_name!r} "
                     f"({len(data.runs)} runs; k/n = cells where the claim holds / cells checked, n/t = not tested)",
                     fontsize=9)
        return fig


# -- the README -------------------------------------------------------------------------------------

def _values_text(data: StudyData, key_row: Mapping[str, Any]) -> str:
    return ", ".join(f"{_short(r)} = {key_row[r]}" for r in data.readings)


def _names(items: Sequence[str], limit: int = 12) -> str:
    return ", ".join(items) if len(items) <= limit else ", ".join(items[:limit]) + f" and {len(items) - limit} more"


def _common_values(data: StudyData, rows: pd.DataFrame, all_rows: pd.DataFrame) -> list[str]:
    """Reading values shared by every row of ``rows`` but not by every configuration."""
    common = []
    for reading in data.readings:
        values = set(rows[reading])
        if len(values) == 1 and len(set(all_rows[reading])) > 1:
            common.append(f"{_short(reading)} = {next(iter(values))}")
    return common


def _verdict_lines(data: StudyData, claims: pd.DataFrame) -> list[str]:
    lines = []
    untested = [n for n in range(1, 5) if (claims[f"claim{n}_strict"] == NOT_TESTED).all()]
    if untested:
        missing = sorted({m for n in untested for m in CLAIM_METHODS[n]} - set(data.trained["method"]))
        lines.append(f"- Claims {', '.join(map(str, untested))} are **not tested**: the sweep has no runs of "
                     f"method{'s' if len(missing) > 1 else ''} {', '.join(f'({m})' for m in missing)}.")
    for criterion in CRITERIA:
        columns = [f"claim{n}_{criterion}" for n in range(1, 5)]
        reproduced = (claims[columns] == claim_checks.REPRODUCED)
        count = reproduced.sum(axis=1)
        every = claims[count == 4]
        label = "the strict criterion (as stored)" if criterion == "strict" else \
            f"the tolerant criterion ({data.window} completed iterations within {100 * data.tolerance:g} %)"
        if every.empty:
            lines.append(f"- Under {label}, **no configuration reproduces all four claims** "
                         f"(of {len(claims)} configurations).")
        else:
            shown = "; ".join(f"{r['configuration']} ({_values_text(data, r)})" for r in every.to_dict("records")[:8])
            lines.append(f"- Under {label}, **{len(every)} of {len(claims)} configurations reproduce all four "
                         f"claims**: {shown}{' …' if len(every) > 8 else ''}.")
        best = int(count.max()) if len(count) else 0
        if 0 < best < 4:
            tops = list(claims.loc[count == best, "configuration"])
            lines.append(f"  The most claims any configuration reproduces is {best} of 4 "
                         f"({len(tops)} configuration{'s' if len(tops) > 1 else ''}: {_names(tops)}).")
        elif best == 0:
            lines.append("  No configuration reproduces any claim in full.")
    return lines


def _claim_lines(data: StudyData, claims: pd.DataFrame) -> list[str]:
    lines = []
    for number in range(1, 5):
        claim = claim_checks.CLAIMS[number][0]
        parts = []
        for criterion in CRITERIA:
            column = claims[f"claim{number}_{criterion}"]
            if (column == NOT_TESTED).all():
                parts = ["not tested"]
                break
            held = claims[column == claim_checks.REPRODUCED]
            partly = int((column == claim_checks.PARTLY).sum())
            text = f"{criterion}: reproduced in {len(held)} of {len(claims)} configurations, partly in {partly}"
            common = _common_values(data, held, claims) if len(held) else []
            if common:
                text += f" — every one with {', '.join(common)}"
            if number == 1 and len(held):
                vacuous = int(held[f"claim1_{criterion}_vacuous"].sum())
                if vacuous:
                    text += (f"; in {vacuous} of them no run of (c), (d) or (e) converged either, so it holds "
                             "only vacuously there")
            parts.append(text)
        lines.append(f"- **Claim {number}**, {claim}: " + "; ".join(parts) + ".")
    return lines


def _by_value_table(data: StudyData, claims: pd.DataFrame) -> list[str]:
    header = "| reading | value | " + " | ".join(f"claim {n} ({c})" for c in CRITERIA for n in range(1, 5)) + " |"
    lines = [header, "|" + "---|" * 10]
    for reading in data.readings:
        for value in data.order[reading]:
            rows = claims[claims[reading].map(lambda v, value=value: v == value)]
            cells = []
            for criterion in CRITERIA:
                for number in range(1, 5):
                    column = rows[f"claim{number}_{criterion}"]
                    if (column == NOT_TESTED).all():
                        cells.append("n/t")
                    else:
                        cells.append(f"{int((column == claim_checks.REPRODUCED).sum())} "
                                     f"(+{int((column == claim_checks.PARTLY).sum())}) / {len(rows)}")
            lines.append(f"| {_short(reading)} | {value} | " + " | ".join(cells) + " |")
    return lines


def _effects_tables(effects: pd.DataFrame) -> list[str]:
    lines = []
    alone = effects[effects["kind"] == "alone"]
    for criterion in CRITERIA:
        part = alone[alone["criterion"] == criterion]
        lines += [f"Flipping one reading ({criterion} criterion): flips / pairs (↑ better with the second value, "
                  "↓ worse)", "", "| reading | values | claim 1 | claim 2 | claim 3 | claim 4 |", "|---|---|---|---|---|---|"]
        for reading, group in part.groupby("reading", sort=False):
            cells = []
            for number in range(1, 5):
                r = group[group["claim"] == number].iloc[0]
                cells.append("—" if not r.pairs else f"{r.flips}/{r.pairs} (↑{r.up} ↓{r.down})")
            lines.append(f"| {_short(reading)} | {group['values'].iloc[0]} | " + " | ".join(cells) + " |")
        lines.append("")
    pairs = effects[(effects["kind"] == "pair") & (effects["joint_only"].fillna(0) > 0)]
    pairs = pairs.sort_values(["joint_only", "criterion", "claim"], ascending=[False, True, True], kind="stable")
    lines += ["Interactions that matter — pairs of readings whose joint flip changes a claim's verdict where neither "
              "flip alone does (joint-only squares; definition below):", ""]
    if pairs.empty:
        lines += ["None: in every square of two readings, the verdict changes under a single flip whenever it "
                  "changes at all.", ""]
    else:
        lines += ["| readings | claim | criterion | joint-only squares | interacting squares | squares | odd corner |",
                  "|---|---|---|---|---|---|---|"]
        for r in pairs.head(25).itertuples(index=False):
            lines.append(f"| {_short(r.reading)} × {_short(r.other)} | {r.claim} | {r.criterion} | {r.joint_only} | "
                         f"{r.interacting} | {r.squares} | {r.joint_at} |")
        if len(pairs) > 25:
            lines.append(f"| … {len(pairs) - 25} more in effects.csv | | | | | | |")
        lines.append("")
    return lines


def _untrained_lines(data: StudyData, table: pd.DataFrame) -> list[str]:
    if data.untrained.empty:
        return ["The sweep has no untrained runs (`learning.learner = \"none\"`), so the tables cannot say what "
                "learning adds over chance; `untrained_completion_pct` is empty."]
    cells = table.dropna(subset=["untrained_completion_pct"])
    better = int((cells["completion_pct"] > cells["untrained_completion_pct"]).sum())
    felt = ", ".join(f"`{r}`" for r in data.felt) or "none of the readings"
    return [f"Untrained play ({len(data.untrained)} runs, crossed with {felt}) completes "
            f"{_pct(data.untrained['completed_iterations'].sum(), data.untrained['iterations'].sum()):.1f} % of its "
            f"iterations; trained runs complete more than untrained play in the same cell in {better} of "
            f"{len(cells)} configuration × method × HOSVs cells."]


def _grid_lines(data: StudyData) -> list[str]:
    spec = data.spec
    base = flatten(spec.get("base", {}))
    seeds = int(spec.get("seeds", 1))
    lines = [f"Sweep {data.sweep_id} {data.sweep_name!r}: {seeds} seed{'s' if seeds != 1 else ''} (root seed "
             f"{spec.get('root_seed')}), budget {base.get('convergence.max_iterations')} iterations, strict "
             f"criterion {base.get('convergence.window')} consecutive completed iterations within "
             f"{100 * float(base.get('convergence.tolerance', 0)):g} %.", ""]
    lines += [f"- `{k}` = {json.dumps(v)}" for k, v in spec.get("grid", {}).items()]
    for number, case in enumerate(spec.get("cases", []), start=1):
        lines.append(f"- case {number}: " + " × ".join(f"`{k}` = {json.dumps(v)}" for k, v in case.items()))
    lines += ["", f"Finished runs: {len(data.runs)} ({len(data.trained)} trained, {len(data.untrained)} untrained)"
              + (f"; not finished, left out: {', '.join(f'{n} {s}' for s, n in sorted(data.skipped.items()))}"
                 if data.skipped else "") + ". Readings (fields that vary among the trained runs): "
              + ", ".join(f"`{r}`" for r in data.readings) + "."]
    return lines


def provenance_lines(data: StudyData) -> list[str]:
    """Which model computed the runs: a run's stored fingerprint equals the one its stored configuration gets
    now only if it was made at this model revision (the revision is part of every fingerprint), so the
    sentence "model revision N" below is checked, not assumed (tests/test_results_current.py reads it)."""
    runs = data.runs
    if "config" not in runs or "config_fingerprint" not in runs:
        return ["The runs carry no stored configuration fingerprints: the model revision cannot be checked."]
    current = sum(_fingerprint_now(config) == stored
                  for config, stored in zip(runs["config"], runs.get("config_fingerprint", [None] * len(runs))))
    versions = sorted({str(v) for v in runs.get("package_version", pd.Series(dtype=str)).dropna()})
    commits = sorted({str(c)[:7] for c in runs.get("git_commit", pd.Series(dtype=str)).dropna()})
    made = (f"truss-des {', '.join(versions)}" if versions else "truss-des") + (
        f", commit {', '.join(commits)}" if commits else "")
    if current == len(runs):
        return [f"Computed at model revision {MODEL_REVISION} ({made}): the stored fingerprint of every one of the "
                f"{len(runs)} runs is the one its configuration gets at this revision."]
    return [f"**Stale:** {len(runs) - current} of the {len(runs)} runs were computed at another model revision than "
            f"the current {MODEL_REVISION} ({made}); rerun the sweep before reading these results."]


def _fingerprint_now(config: Mapping[str, Any]) -> str | None:
    try:
        return build_config(dict(config)).fingerprint()
    except ConfigError:
        return None


def _cost_lines(data: StudyData) -> list[str]:
    runs = data.runs
    lines = []
    wall = runs.get("wall_time", pd.Series(dtype=float)).dropna()
    if len(wall):
        lines.append(f"Stored run times: {_duration(wall.sum())} in total over {len(wall)} runs (mean "
                     f"{wall.mean():.1f} s, longest {wall.max():.1f} s), so about {_duration(wall.sum() / 2)} of wall "
                     "time on 2 workers; times measured on whatever else the machine was running.")
    started = pd.to_datetime(runs.get("started_at", pd.Series(dtype="datetime64[ns]"))).min()
    finished = pd.to_datetime(runs.get("finished_at", pd.Series(dtype="datetime64[ns]"))).max()
    if pd.notna(started) and pd.notna(finished):
        lines.append(f"The runs were stored between {started:%Y-%m-%d %H:%M} and {finished:%Y-%m-%d %H:%M} (UTC as "
                     "stored; includes any pause between resumed invocations).")
    if data.db_bytes is not None:
        lines.append(f"Database file: {data.db_bytes / 1e6:.1f} MB.")
    if data.replayed:
        lines.append(f"The report re-simulated {data.replayed} runs that had stopped at the strict criterion before "
                     "the tolerant one could decide (each replay checked against the stored iterations).")
    return lines or ["No run times are stored."]


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.0f} min" if seconds < 7200 else f"{seconds / 3600:.1f} h"


def readme_text(data: StudyData, table: pd.DataFrame, claims: pd.DataFrame, effects: pd.DataFrame,
                commands: Sequence[str]) -> str:
    lines = [f"# Reproduction study: the claims of Fig. 9 in {len(claims)} configurations of "
             f"{len(data.readings)} readings", "",
             "Written by `truss-des report --study reproduction` from the database; every sentence below is "
             "computed from `claims.csv`, `configurations.csv` and `effects.csv`. A *configuration* is one "
             "combination of reading values (open choices of the model, docs/model.md); "
             "`claims_map.png` shows each configuration's verdicts.", "", "## Verdict", ""]
    lines += _verdict_lines(data, claims) + [""] + _claim_lines(data, claims) + [""]
    lines += ["## Which readings reproduce which claims", "",
              "Configurations with the reading at that value where the claim is reproduced (+ partly) / all "
              "configurations with that value:", ""]
    lines += _by_value_table(data, claims) + ["", "## Effects", ""] + _effects_tables(effects)
    lines += ["## Learning against untrained play", ""] + _untrained_lines(data, table) + [""]
    lines += ["## Definitions", "",
              "- Verdicts (`truss_des/report/claims.py`, as in `results/paper/claims.md`): **reproduced** — the "
              "claim holds in every cell it is checked in (a cell is one method at one team size for claims 1 and 2, "
              "one team size for claims 3 and 4); **partly** — in some; **not reproduced** — in none. **not "
              "tested** — the sweep has no runs of a method the claim is about (claim 1: a, b; claims 2, 3: c, d, "
              "e; claim 4: all five). `k/n` = cells holding / cells checked.",
              f"- Strict = the criterion the runs were stored with; tolerant = {data.window} consecutive completed "
              f"iterations within {100 * data.tolerance:g} %, re-decided from the stored iterations "
              "(`post_hoc_convergence`; runs that stopped before it could decide are re-simulated).",
              "- Flip alone: a *pair* is two configurations that differ in one reading only; the claim *flips* when "
              "their verdicts differ; ↑ counts flips where the reading's second value (in the sweep file's order) "
              "has the better verdict (not reproduced < partly < reproduced), ↓ the others. Not-tested verdicts "
              "take part in no pair.",
              "- Interactions: a *square* is four configurations that agree on every reading but two, r and s, and "
              "take both values of each. It is *interacting* when the interaction contrast v(r,s both flipped) − "
              "v(r flipped) − v(s flipped) + v(neither), with verdicts ranked 0, 1, 2, is not zero (what flipping r "
              "does depends on s); *joint-only* when three corners share a verdict and the fourth differs — from the "
              "opposite corner neither single flip changes the verdict, the joint flip does. The *odd corner* is "
              "the fourth corner's values. An interaction *matters* when it has at least one joint-only square.",
              "- Untrained completion % of a cell: completed / all iterations of the untrained runs with the same "
              "number of HOSVs and the same values of the readings untrained play is crossed with.", ""]
    lines += ["## The grid", ""] + _grid_lines(data) + [""]
    lines += ["## Regenerate", "", "From the repository root (`WORKERS=N` sets the worker processes of `run.sh`):",
              "", "```sh"] + list(commands) + ["```", ""]
    lines += ["## Provenance", ""] + provenance_lines(data) + [""]
    lines += ["## Cost", ""] + _cost_lines(data) + [""]
    lines += ["## Files", "",
              "- `configurations.csv` — configuration × method × HOSVs: runs, completion %, converged strict and "
              "tolerant, mean iterations and learned steps over converged runs (strict; `_tolerant` columns), "
              "frozen runs (empty where the database does not record them), untrained runs and completion % of the "
              "same cell.",
              "- `claims.csv` — configuration: each claim's verdict and `k/n` cells, strict and tolerant.",
              "- `effects.csv` — `kind = alone`: reading, pairs, flips, up, down; `kind = pair`: reading × other, "
              "squares, interacting, joint_only, joint_at; per claim and criterion.",
              "- `claims_map.png` / `.svg`; `configs/` — the sweep as stored, as a sweep file; `run.sh` — the "
              "commands above.",
              "- `mechanism.md` — why, in numbers: where the deadlock penalty lands, saturation, freezing "
              "(`python -m truss_des.report.mechanism`, from the companion sweep `--preset reproduction-mechanism` "
              "stored with its whole trace; the report leaves the file as it is).", ""]
    return "\n".join(lines)


# -- configs/ and run.sh ----------------------------------------------------------------------------

def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items() if v is not None) + "}"
    raise ReportError(f"cannot write {value!r} into a sweep file")


def _toml_key(key: Any) -> str:
    text = str(key)
    return text if text.replace("_", "").replace("-", "").isalnum() and text.isascii() else json.dumps(text)


def spec_toml(name: str, spec: Mapping[str, Any], sweep_id: int, trace: str = "full") -> str:
    """The stored sweep as a sweep file: ``truss-des sweep --config`` on it plans exactly the stored runs.

    ``trace`` is the level the runs were stored at; it is not part of the stored spec (it does not change
    which runs a sweep is), so it is written from the runs, lest the file store a study of thousands of
    runs in full."""
    base = spec.get("base", {})
    lines = [f"# Sweep {sweep_id} {name!r} as stored in the database, every base field resolved (written by",
             "# `truss-des report --study reproduction`; the shipped preset may have changed since).",
             f"name = {_toml_value(name)}", f"seeds = {_toml_value(spec.get('seeds', 1))}",
             f"root_seed = {_toml_value(spec.get('root_seed', 0))}"]
    if trace != "full":
        lines.append(f"trace = {_toml_value(trace)}  # how much of each run was stored (docs/schema.md)")
    lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in base.items() if v is not None and not isinstance(v, Mapping)]
    for section, table in base.items():
        if isinstance(table, Mapping):
            lines += ["", f"[{_toml_key(section)}]"]
            lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in table.items() if v is not None]
    lines += ["", "[grid]"] + [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in spec.get("grid", {}).items()]
    for case in spec.get("cases", []):
        lines += ["", "[[grid.cases]]"] + [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in case.items()]
    return "\n".join(lines) + "\n"


def _report_options(data: StudyData) -> str:
    options = ""
    if not data.sweep_name.startswith(SWEEP_PREFIX):
        options += " --sweep 1"  # a database made by these commands holds this one sweep
    if (data.window, data.tolerance) != TOLERANT:
        options += f" --window {data.window} --tolerance {data.tolerance:g}"
    return options


def commands(data: StudyData, out_shown: str) -> list[str]:
    """The commands that regenerate the directory, from the repository root (what ``run.sh`` runs)."""
    return [f"{out_shown}/run.sh repro.db        # or, step by step:",
            f"truss-des sweep --config {out_shown}/configs/{data.sweep_name}.toml --db repro.db --workers 2 --quiet",
            f"truss-des report --db repro.db --out {out_shown} --study reproduction{_report_options(data)}",
            "# the mechanism (mechanism.md), from a small companion sweep with the whole trace:",
            "truss-des sweep --preset reproduction-mechanism --db mech.db --workers 2 --quiet",
            f"python -m truss_des.report.mechanism --db mech.db --out {out_shown}/mechanism.md"]


def run_sh(data: StudyData) -> str:
    """``run.sh``: the same commands, from wherever it is called (paths relative to the script)."""
    return "\n".join([
        "#!/usr/bin/env bash",
        "# Regenerate this directory (written by `truss-des report --study reproduction`): the stored sweep, as",
        f"# the sweep file configs/{data.sweep_name}.toml, then the report. The sweep resumes: run it again after an",
        "# interruption and stored runs are reused. The database is not committed.",
        "#",
        "#   run.sh [DB [MECH_DB]]   (defaults: repro.db and mech.db in the working directory; WORKERS=N",
        "#                           processes, default 2)",
        "set -euo pipefail",
        'here="$(cd "$(dirname "$0")" && pwd)"',
        'db="${1:-repro.db}"',
        f'truss-des sweep --config "$here/configs/{data.sweep_name}.toml" --db "$db" --workers "${{WORKERS:-2}}" --quiet',
        f'truss-des report --db "$db" --out "$here" --study reproduction{_report_options(data)}',
        "# the mechanism (mechanism.md): a companion sweep with the whole trace (truss_des/report/mechanism.py)",
        'mech="${2:-mech.db}"',
        'truss-des sweep --preset reproduction-mechanism --db "$mech" --workers "${WORKERS:-2}" --quiet',
        'python -m truss_des.report.mechanism --db "$mech" --out "$here/mechanism.md"',
    ]) + "\n"


def _shown(out: Path) -> str:
    """``out`` relative to the working directory (the repository root in the commands), never absolute."""
    try:
        return Path(out).resolve().relative_to(Path.cwd().resolve()).as_posix() or "."
    except ValueError:
        return Path(out).name


# -- writing ----------------------------------------------------------------------------------------

def _write_text(path: Path, text: str) -> Path:
    with path.open("w", encoding="utf-8", newline="\n") as handle:
        handle.write(text)
    return path


def write_study(url: Target, out: str | Path, *, study: str = "reproduction", sweep_id: int | None = None,
                window: int | None = None, tolerance: float | None = None,
                progress: Callable[[str], None] | None = None) -> StudyReport:
    """Read and check everything, then write the study's files into ``out`` (nothing written on an error)."""
    from truss_des.report.report import prepare_output

    if study not in STUDIES:
        raise ReportError(f"--study: unknown study {study!r}; available: {', '.join(STUDIES)}, baselines")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ReportError(f"--out {out} is a file, not a directory")
    data = load_study(url, sweep_id, TOLERANT[0] if window is None else window,
                      TOLERANT[1] if tolerance is None else tolerance, progress)
    table, claims = configurations_frame(data), claims_frame(data)
    effects = effects_frame(data, claims)
    shown = _shown(out)
    out = prepare_output(out)
    files: list[Path] = []
    try:
        (out / "configs").mkdir(exist_ok=True)
        for name, frame in (("configurations.csv", table), ("claims.csv", claims), ("effects.csv", effects)):
            frame.to_csv(out / name, index=False, float_format="%.6g", lineterminator="\n")
            files.append(out / name)
        files += figures.save(claims_map(data, claims), out / "claims_map")
        files.append(_write_text(out / "configs" / f"{data.sweep_name}.toml",
                                 spec_toml(data.sweep_name, data.spec, data.sweep_id, data.trace)))
        files.append(_write_text(out / "run.sh", run_sh(data)))
        (out / "run.sh").chmod(0o755)
        files.append(_write_text(out / "README.md", readme_text(data, table, claims, effects,
                                                                commands(data, shown))))
    except OSError as exc:
        raise ReportError(f"cannot write the report into {out}: {exc.strerror or exc}") from None
    return StudyReport(data, table, claims, effects, files)
