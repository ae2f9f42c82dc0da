"""``truss-des report --study failsafe``: how each method recovers when an HOSV fails mid-task (issue 15).

The failsafe preset (``truss_des/presets/failsafe.toml``) makes one HOSV fail at a fixed iteration F of every
run, crossing methods (a)–(e) and untrained play with fault modes, team sizes and seeds. This module reads
the stored runs, their iterations and faults and writes ``results/failsafe/``:

* ``runs.csv`` — one row per run: method, fault mode, HOSVs, seed; completion % and mean steps of the
  completed iterations in the ``WINDOW`` iterations before F and after it; iterations from F to the first
  completed truss, to strict convergence (the stored criterion, counted afresh from F) and to tolerant
  convergence (``TOLERANT``: 10 completed iterations within 20 %); whether it recovered, and whether the run
  stopped because the truss had become impossible (``runs.impossible_at``, with the reason);
* ``summary.csv`` / ``summary.md`` — the same per method and fault mode (all team sizes and seeds), and
  ``by_hosv.csv`` per method, fault mode and team size;
* ``recovery.png`` / ``.svg`` — the completion rate around the fault, one panel per fault mode, one line per
  method; ``README.md`` — the verdict on the paper's fail-safe claim in words, computed from these numbers,
  and the commands.

Definitions (also in the README): a run *recovers* when, after the fault, its steps converge again under the
tolerant criterion (or the stored one); a run that stopped impossible, or ran out its budget without, never
recovers. After the fault a run stops at (strict) convergence; the iterations it did not run count as what
it converged to (completed) in the completion curve, and those of a run stopped as impossible as failed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pandas as pd
from matplotlib.figure import Figure

from truss_des.db import loaders
from truss_des.db.database import Database, Target
from truss_des.report import figures
from truss_des.report import sweeps as stored_sweeps
from truss_des.report.summary import ReportError, as_dict, flatten
from truss_des.sim.learner import first_convergence

SWEEP_PREFIX = "failsafe"
WINDOW = 50  # iterations before and after the fault that "before" and "after" average over
TOLERANT = (10, 0.2)
CURVE = 20  # moving average of the completion curve, in iterations
METHOD_ORDER = ("a", "b", "c", "d", "e", "untrained")
MODE_ORDER = ("stop", "leave", "slow", "sensor")
FAILSAFE_CLAIMED = ("c", "d", "e")  # the paper: (c)-(e) complete the task; they are the fail-safe choice
NOT_CLAIMED = ("a", "b")


@dataclass(frozen=True)
class FailsafeReport:
    runs: pd.DataFrame
    summary: pd.DataFrame
    by_hosv: pd.DataFrame
    files: list[Path]
    verdict: str
    sweep_name: str


def choose_sweeps(url: Target, sweep_id: int | None) -> tuple[list[int], str]:
    """The study's sweeps: every sweep named like ``sweep_id`` (or like the failsafe preset), so that a study
    run in passes (``--seeds 2``, then ``--seeds 5``: the second reuses the first's runs) is read whole."""
    sweeps = loaders.load_sweeps(url)
    listing = stored_sweeps.listing(sweeps)
    if sweep_id is not None:
        name = str(stored_sweeps.sweep_by_id(sweeps, sweep_id)["name"])
    else:
        names = sorted({str(n) for n in sweeps["name"] if str(n).startswith(SWEEP_PREFIX)})
        if not names:
            raise ReportError(f"the database holds no failsafe sweep (sweeps: {listing}); run "
                              "`truss-des sweep --preset failsafe --db DB` first, or name a sweep with --sweep ID")
        if len(names) > 1:
            raise ReportError(f"the database holds failsafe sweeps of {len(names)} names ({', '.join(names)}); "
                              f"choose one with --sweep ID (sweeps: {listing})")
        name = names[0]
    ids = [int(i) for i in sweeps.loc[sweeps["name"].astype(str) == name, "id"]]
    return ids, name


def _method(flat: Mapping[str, Any]) -> str:
    return "untrained" if flat.get("learning.learner") == "none" else str(flat.get("learning.method"))


def _fault(config: Mapping[str, Any]) -> dict[str, Any] | None:
    events = (config.get("faults") or {}).get("events") or []
    return events[0] if len(events) == 1 else None


def _first(numbers: Sequence[int], outcomes: Sequence[str], start: int) -> int | None:
    for number, outcome in zip(numbers, outcomes):
        if number >= start and outcome == "complete":
            return number - start
    return None


def _mean(values: Sequence[float]) -> float:
    values = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return sum(values) / len(values) if values else math.nan


def run_rows(runs: pd.DataFrame, iterations: pd.DataFrame) -> pd.DataFrame:
    """One row per run with a single listed fault: the measures before and after it."""
    rows = []
    grouped = {int(k): g.sort_values("number") for k, g in iterations.groupby("run_id")}
    for run in runs.itertuples():
        config = as_dict(run.config)
        event = _fault(config)
        if event is None:
            continue
        flat = flatten(config)
        fault_at = int(event["iteration"])
        its = grouped.get(int(run.id))
        if its is None:
            continue
        numbers, outcomes, steps = list(its["number"]), list(its["outcome"]), list(its["steps"])
        before = [(o, s) for n, o, s in zip(numbers, outcomes, steps) if fault_at - WINDOW <= n < fault_at]
        after = [(o, s) for n, o, s in zip(numbers, outcomes, steps) if fault_at <= n < fault_at + WINDOW]
        post = [(o, s) for n, o, s in zip(numbers, outcomes, steps) if n >= fault_at]
        tolerant, _ = first_convergence([o for o, _ in post], [s for _, s in post], *TOLERANT)
        strict = (int(run.convergence_iteration) - fault_at + 1) if bool(run.converged) else None
        impossible_at = getattr(run, "impossible_at", None)
        impossible = impossible_at is not None and not pd.isna(impossible_at)
        budget = int(run.max_iterations)
        converged_after = strict is not None
        # the iterations after the fault the run did not run: converged = its plan repeats (complete);
        # impossible or frozen = nothing completes
        missing = max(0, min(fault_at + WINDOW, budget + 1) - fault_at - len(after))
        after_done = sum(o == "complete" for o, _ in after) + (missing if converged_after else 0)
        after_count = len(after) + missing
        recovered = tolerant is not None or converged_after
        rows.append({
            "run_id": int(run.id), "method": _method(flat), "mode": event["mode"], "hosv": int(run.hosv),
            "seed": int(run.seed), "fault_iteration": fault_at, "fault_step": int(event.get("step", 0)),
            "iterations": int(run.iterations),
            "completed_before_pct": 100 * sum(o == "complete" for o, _ in before) / len(before) if before else math.nan,
            "completed_after_pct": 100 * after_done / after_count if after_count else math.nan,
            "steps_before": _mean([s for o, s in before if o == "complete"]),
            "steps_after": _mean([s for o, s in post if o == "complete"][-WINDOW:]),
            "first_completion_after": _first(numbers, outcomes, fault_at),
            "recovery_strict": strict, "recovery_tolerant": None if tolerant is None else int(tolerant),
            # iterations from the fault to the end of the first window that converges again, either criterion
            "recovery": min(v for v in (strict, tolerant) if v is not None) if recovered else None,
            "recovered": recovered, "impossible": impossible,
            "impossible_reason": run.impossible_reason if impossible else None,
            "frozen": getattr(run, "frozen_at", None) is not None and not pd.isna(getattr(run, "frozen_at", None)),
        })
    frame = pd.DataFrame(rows)
    if frame.empty:
        raise ReportError("the sweep holds no finished run with exactly one listed fault (faults.events)")
    return _ordered(frame, ["method", "mode", "hosv", "seed"])


def _ordered(frame: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    frame = frame.copy()
    if "method" in frame:
        frame["method"] = pd.Categorical(frame["method"], [m for m in METHOD_ORDER if m in set(frame["method"])])
    if "mode" in frame:
        frame["mode"] = pd.Categorical(frame["mode"], [m for m in MODE_ORDER if m in set(frame["mode"])])
    return frame.sort_values(keys, kind="stable").reset_index(drop=True)


def balanced(rows: pd.DataFrame) -> tuple[pd.DataFrame, int]:
    """The largest balanced block of runs: team sizes and seeds such that every method x fault mode x team
    size cell holds every one of those seeds. A study cut short between two passes (docs/sweep.md) then
    compares like with like; also returns how many finished runs that leaves out."""
    combos = rows.groupby(["method", "mode"], observed=True).ngroups
    seeds_of: dict[int, set[int]] = {}
    for hosv, part in rows.groupby("hosv"):
        cells = part.groupby(["method", "mode"], observed=True)["seed"].apply(set)
        if len(cells) == combos:  # a team size missing a whole method x mode cell cannot be part of the block
            seeds_of[int(hosv)] = set.intersection(*cells)
    best: tuple[int, int, tuple[int, ...], set[int]] = (0, 0, (), set())
    sizes = sorted(seeds_of)
    for mask in range(1, 2 ** len(sizes)):
        chosen = tuple(h for k, h in enumerate(sizes) if mask >> k & 1)
        common = set.intersection(*(seeds_of[h] for h in chosen))
        score = (len(chosen) * len(common), len(chosen))
        if score > best[:2]:
            best = (*score, chosen, common)
    _, _, chosen, common = best
    kept = rows[rows["hosv"].isin(chosen) & rows["seed"].isin(common)].reset_index(drop=True)
    return kept, len(rows) - len(kept)


def summarize(rows: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """Per group: runs, completion % before/after, steps before/after, recovery times, never recovered, impossible."""
    out = []
    for key, group in rows.groupby(keys, observed=True, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        recovery = group["recovery"].dropna()
        first = group["first_completion_after"].dropna()
        out.append({**dict(zip(keys, key)), "runs": len(group),
                    "completed_before_pct": group["completed_before_pct"].mean(),
                    "completed_after_pct": group["completed_after_pct"].mean(),
                    "steps_before": group["steps_before"].mean(), "steps_after": group["steps_after"].mean(),
                    "completing_again": f"{len(first)}/{len(group)}",
                    "first_completion_after": first.mean() if len(first) else math.nan,
                    "recovered": f"{int(group['recovered'].sum())}/{len(group)}",
                    "recovery": recovery.mean() if len(recovery) else math.nan,
                    "recovery_median": recovery.median() if len(recovery) else math.nan,
                    "converged_again_strict": f"{int(group['recovery_strict'].notna().sum())}/{len(group)}",
                    "never_recovered": int((~group["recovered"]).sum()),
                    "impossible": int(group["impossible"].sum())})
    return pd.DataFrame(out)


def completion_curves(runs: pd.DataFrame, iterations: pd.DataFrame, rows: pd.DataFrame) -> pd.DataFrame:
    """Per method, mode and iteration relative to the fault: the share of runs completing (moving average)."""
    budget = {int(r.id): int(r.max_iterations) for r in runs.itertuples()}
    info = {int(r.run_id): r for r in rows.itertuples()}
    series = []
    for run_id, its in iterations.groupby("run_id"):
        row = info.get(int(run_id))
        if row is None:
            continue
        done = dict(zip(its["number"], its["outcome"] == "complete"))
        last = max(done)
        fill = bool(row.recovery_strict is not None and not pd.isna(row.recovery_strict))
        values = [done.get(n, fill if n > last else False) for n in range(1, budget[int(run_id)] + 1)]
        frame = pd.DataFrame({"relative": [n - row.fault_iteration for n in range(1, len(values) + 1)],
                              "complete": values})
        frame["method"], frame["mode"] = row.method, row.mode
        series.append(frame)
    curves = pd.concat(series).groupby(["mode", "method", "relative"], observed=True)["complete"].mean().reset_index()
    curves["complete"] = curves.groupby(["mode", "method"], observed=True)["complete"].transform(
        lambda s: s.rolling(CURVE, min_periods=1).mean())
    return curves


def recovery_figure(curves: pd.DataFrame) -> Figure:
    modes = [m for m in MODE_ORDER if m in set(curves["mode"])]
    figure = Figure(figsize=(4.2 * len(modes), 3.6), layout="constrained")
    axes = figure.subplots(1, len(modes), sharey=True, squeeze=False)[0]
    styles = {"a": ("#999999", "--"), "b": ("#666666", ":"), "c": ("#1b9e77", "-"), "d": ("#d95f02", "-"),
              "e": ("#7570b3", "-"), "untrained": ("#000000", "-.")}
    for ax, mode in zip(axes, modes):
        part = curves[curves["mode"] == mode]
        for method in METHOD_ORDER:
            line = part[part["method"] == method]
            if line.empty:
                continue
            color, style = styles[method]
            ax.plot(line["relative"], 100 * line["complete"], style, color=color, linewidth=1.2,
                    label=f"({method})" if method != "untrained" else "untrained")
        ax.axvline(0, color="#cc0000", linewidth=0.8)
        ax.set_title(f"fault: {mode}")
        ax.set_xlabel("iterations after the fault")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"runs completing (%), {CURVE}-iteration mean")
    labelled: dict[str, Any] = {}
    for ax in axes:  # one legend for every method drawn in any panel
        for handle, label in zip(*ax.get_legend_handles_labels()):
            labelled.setdefault(label, handle)
    figure.legend(list(labelled.values()), list(labelled), loc="outside right center", fontsize=8)
    return figure


def _fmt(value: Any, digits: int = 0) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def markdown_table(summary: pd.DataFrame) -> list[str]:
    head = ("| method | fault | runs | completed before % | after % | steps before | after | completing again "
            "| first completion (iter.) | recovered | recovery (iter., mean / median) | converged again (strict) | never | "
            "impossible |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in summary.itertuples():
        method = f"({r.method})" if r.method != "untrained" else "untrained"
        lines.append(f"| {method} | {r.mode} | {r.runs} | {_fmt(r.completed_before_pct)} | "
                     f"{_fmt(r.completed_after_pct)} | {_fmt(r.steps_before)} | {_fmt(r.steps_after)} | "
                     f"{r.completing_again} | {_fmt(r.first_completion_after, 1)} | {r.recovered} | "
                     f"{_fmt(r.recovery)} / {_fmt(r.recovery_median)} | {r.converged_again_strict} | {r.never_recovered} | "
                     f"{r.impossible} |")
    return lines


def _group(rows: pd.DataFrame, methods: Sequence[str], mode: str) -> pd.DataFrame:
    return rows[rows["method"].isin(methods) & (rows["mode"] == mode)]


def verdict(rows: pd.DataFrame) -> tuple[str, list[str]]:
    """The paper's claim read for faults: (c)-(e) get the team back to completed trusses, (a), (b) do not.

    Per fault mode: (c)-(e) *hold* the claim when their runs recover more often than those of (a), (b) and
    of untrained play, and complete more after the fault than both. Supported = in every mode where some run
    can still build; partly = in some; not supported = in none.
    """
    lines, held, checked = [], 0, 0
    for mode in [m for m in MODE_ORDER if m in set(rows["mode"])]:
        claimed, other = _group(rows, FAILSAFE_CLAIMED, mode), _group(rows, NOT_CLAIMED, mode)
        untrained = _group(rows, ("untrained",), mode)
        if claimed.empty or other.empty:
            continue
        possible = rows[(rows["mode"] == mode) & ~rows["impossible"]]
        if possible.empty:
            lines.append(f"- **{mode}**: every run stopped as impossible (the wreck blocks the truss for good): no "
                         "method can recover, the claim cannot be tested.")
            continue
        checked += 1
        rec = {name: frame["recovered"].mean() for name, frame in
               (("c-e", claimed), ("a-b", other), ("untrained", untrained)) if not frame.empty}
        done = {name: frame["completed_after_pct"].mean() for name, frame in
                (("c-e", claimed), ("a-b", other), ("untrained", untrained)) if not frame.empty}
        holds = all(rec["c-e"] > rec[k] and done["c-e"] > done[k] for k in rec if k != "c-e")
        kept = {name: frame["completed_after_pct"].mean() / frame["completed_before_pct"].mean()
                for name, frame in (("c-e", claimed), ("a-b", other), ("untrained", untrained))
                if not frame.empty and frame["completed_before_pct"].mean() > 0}
        held += holds
        impossible = int(rows[rows["mode"] == mode]["impossible"].sum())
        lines.append(
            f"- **{mode}**: (c)–(e) recover in {100 * rec['c-e']:.0f} % of their runs and complete "
            f"{done['c-e']:.0f} % of the {WINDOW} iterations after the fault; (a), (b) {100 * rec['a-b']:.0f} % and "
            f"{done['a-b']:.0f} %" + (f"; untrained play {100 * rec['untrained']:.0f} % and {done['untrained']:.0f} %"
                                       if "untrained" in rec else "")
            + (f" ({impossible} runs stopped as impossible)" if impossible else "")
            + f" — {'holds' if holds else 'does not hold'}. Completion after the fault as a share of completion "
            "before it: " + ", ".join(f"{label} {100 * kept[key]:.0f} %" for key, label in
                                      (("c-e", "(c)–(e)"), ("a-b", "(a), (b)"), ("untrained", "untrained"))
                                      if key in kept) + ".")
    if not checked:
        return "not tested", lines or ["- the sweep has no runs of both (c)–(e) and (a), (b) under one fault mode."]
    word = "supported" if held == checked else "partly supported" if held else "not supported"
    return word, lines


def readme_text(name: str, rows: pd.DataFrame, summary: pd.DataFrame, word: str, lines: list[str],
                provenance: list[str], commands: list[str], runs: pd.DataFrame, left_out: int = 0) -> str:
    fault_at = sorted(set(rows["fault_iteration"]))
    steps = sorted(set(rows["fault_step"]))
    kinds = {"vertex": int(rows.loc[rows["impossible"], "impossible_reason"].str.contains("vertex").sum()),
             "beam": int(rows.loc[rows["impossible"], "impossible_reason"].str.contains("beam").sum()),
             "team": int(rows.loc[rows["impossible"], "impossible_reason"].str.startswith("only").sum())}
    text = [f"# Fail-safe study: recovery after an HOSV fails (sweep {name!r})", "",
            "Written by `truss-des report --study failsafe` from the database; every number below is computed from "
            "`runs.csv` / `summary.csv`. One HOSV (HOSV 0) fails at step " + ", ".join(map(str, steps))
            + " of iteration " + ", ".join(map(str, fault_at)) + " of each run and stays failed (docs/model.md, "
            "\"Faults\"); the others go on learning. " + _grid_sentence(rows, left_out), "",
            "## Verdict", "",
            f"The paper's claim that (c)–(e) are the fail-safe choice — they get a team with a failed member back to "
            f"completed trusses, (a) and (b) do not — is **{word}** here (defaults of every open choice, "
            f"{len(rows)} runs):", ""] + lines + [
            "",
            "Read with `results/paper/README.md`: with the defaults, (c)–(e) seldom converge even without a fault, so "
            "*recovered* (converging again after the fault) is rare for every method; completion before and after "
            "the fault, and its share kept, say more. The verdict is the rule in `truss_des/report/failsafe.py` "
            "(`verdict`): per fault mode, (c)–(e) must recover more often *and* complete more after the fault than "
            "both (a), (b) and untrained play.",
            "",
            f"Runs stopped because the truss could no longer be built: {int(rows['impossible'].sum())} "
            f"(a stopped HOSV holding a vertex: {kinds['vertex']}; a beam stuck short of its place or on its way "
            f"back: {kinds['beam']}; too few HOSVs left: {kinds['team']}). The run says so "
            "(`runs.impossible_at`, `runs.impossible_reason`) and stops instead of running out its budget.", "",
            "## Per method and fault mode", "", "All team sizes and seeds together (`by_hosv.csv` per team size):", ""]
    text += markdown_table(summary)
    text += ["", "![recovery](recovery.png)", "",
             "## Definitions", "",
             f"- *before* / *after*: the {WINDOW} iterations before the fault iteration F / from F on. Completed % is "
             "of those iterations; steps are the mean steps of the completed ones (after: the last "
             f"{WINDOW} completed iterations of the run after F).",
             "- *completing again*: runs with at least one completed truss from F on; *first completion*: iterations "
             "from F to it (mean over those runs).",
             f"- *recovered*: after F the steps converge again — {TOLERANT[0]} consecutive completed iterations within "
             f"{100 * TOLERANT[1]:g} % (tolerant), or the stored criterion (5 identical); *recovery*: iterations from F "
             "to the end of the first window that converges again under either criterion (mean and median over the "
             "runs that recover); *converged again (strict)*: "
             "runs that converged under the stored criterion (a run stops there; it cannot stop before its fault).",
             "- *never*: runs that did not recover (budget exhausted, frozen, or impossible); *impossible*: runs the "
             "simulation stopped because the faults in force made the truss impossible (a proof, "
             "`FaultSchedule.impossible`).",
             "- In the completion curve (and the after %), the iterations a run did not run because it converged "
             "count as completed, those of a run stopped as impossible as failed.", "",
             "## Commands", "", "From the repository root:", "", "```sh"] + commands + ["```", "",
             "## Provenance", ""] + provenance + [""]
    wall = runs.get("wall_time", pd.Series(dtype=float)).dropna()
    if len(wall):
        text += ["## Cost", "", f"Stored run times: {wall.sum() / 60:.0f} min in total over {len(wall)} runs (mean "
                 f"{wall.mean():.1f} s), about {wall.sum() / 120:.0f} min of wall time on 2 workers, measured while "
                 "other jobs shared the machine.", ""]
    return "\n".join(text)


def _grid_sentence(rows: pd.DataFrame, left_out: int) -> str:
    cells = rows.groupby(["method", "mode", "hosv"], observed=True).ngroups
    seeds = rows["seed"].nunique()
    text = (f"{len(rows)} runs: {rows['method'].nunique()} methods × {rows['mode'].nunique()} fault modes × HOSVs "
            f"{', '.join(map(str, sorted(set(rows['hosv']))))} ({cells} cells) × {seeds} seeds.")
    if left_out:
        text += (f" {left_out} further finished runs are left out: their seeds are not finished in every cell (the "
                 "study was run in passes and cut short, docs/sweep.md).")
    return text


def write_failsafe(url: Target, out: str | Path, *, sweep_id: int | None = None, shown: str = "results/failsafe"
                   ) -> FailsafeReport:
    """Read everything, then write ``runs.csv``, ``summary.csv/.md``, ``by_hosv.csv``, ``recovery.png/.svg`` and
    ``README.md`` into ``out`` (nothing written on an error)."""
    from truss_des.report.report import prepare_output
    from truss_des.report.study import provenance_lines

    database = Database.of(url)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ReportError(f"--out {out} is a file, not a directory")
    chosen, name = choose_sweeps(database, sweep_id)
    runs = loaders.load_runs(database)
    runs = runs[runs["sweep_id"].isin(chosen) & (runs["status"] == "complete")]
    runs = runs.drop_duplicates("run_key").copy()
    if runs.empty:
        raise ReportError(f"sweep {name!r} has no finished runs yet; run its sweep first")
    runs["config"] = [as_dict(c) for c in runs["config"]]
    iterations = loaders.load_iterations(database, run_id=[int(i) for i in runs["id"]])[
        ["run_id", "number", "outcome", "steps"]]
    rows, left_out = balanced(run_rows(runs, iterations))
    summary = summarize(rows, ["method", "mode"])
    by_hosv = summarize(rows, ["method", "mode", "hosv"])
    word, lines = verdict(rows)
    commands = [f"truss-des sweep --preset {name} --db failsafe.db --workers 2",
                f"truss-des report --db failsafe.db --out {shown} --study failsafe"]
    if rows.empty:
        raise ReportError(f"no seed of sweep {name!r} is finished in every cell yet; finish its first pass")
    kept_runs = runs[runs["id"].isin(rows["run_id"])]
    readme = readme_text(name, rows, summary, word, lines, provenance_lines(SimpleNamespace(runs=kept_runs)),
                         commands, kept_runs, left_out)
    figure = recovery_figure(completion_curves(runs, iterations, rows))
    out = prepare_output(out)
    files: list[Path] = []
    try:
        for file_name, frame in (("runs.csv", rows), ("summary.csv", summary), ("by_hosv.csv", by_hosv)):
            frame.to_csv(out / file_name, index=False, float_format="%.6g", lineterminator="\n")
            files.append(out / file_name)
        (out / "summary.md").write_text("\n".join(markdown_table(summary)) + "\n", encoding="utf-8")
        files.append(out / "summary.md")
        files += figures.save(figure, out / "recovery")
        (out / "README.md").write_text(readme, encoding="utf-8")
        files.append(out / "README.md")
    except OSError as exc:
        raise ReportError(f"cannot write the report into {out}: {exc.strerror or exc}") from None
    return FailsafeReport(rows, summary, by_hosv, files, word, name)
