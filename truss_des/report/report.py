"""``truss-des report``: from a stored sweep to Fig. 9, the learning curves, the tables and the claims.

:func:`write_report` reads one selection of runs (:func:`truss_des.report.summary.load_selection`),
optionally re-decides convergence under another criterion from the stored iterations, and writes
into the output directory:

* ``fig9.png`` / ``fig9.svg`` — the paper's Fig. 9;
* ``learning_curves.png`` / ``.svg`` — steps and deadlock rate per iteration, per method and team size;
* ``summary.csv`` / ``summary.md`` — one row per method x HOSVs;
* ``deadlock_subkinds.csv`` — deadlocks per method x HOSVs x kind x sub-kind (also the last section of
  ``summary.md``);
* ``claims.md`` / ``claims.csv`` — each claim of sections 4.2 and 5.1 with its verdict and reason;
* ``sweep.json`` — the sweep as stored (spec, root seed) and the configuration every run shares.

Everything is a function of the database contents: no time stamps, no paths of this machine, sorted
inputs, fixed figure metadata — the same database gives byte-identical files.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from truss_des.config import ConvergenceConfig
from truss_des.db.database import Target
from truss_des.report import claims as claim_checks
from truss_des.report import figures
from truss_des.report.summary import (
    ReportError,
    Selection,
    deadlock_subkinds,
    load_selection,
    post_hoc_convergence,
    subkinds_markdown,
    summarize,
    summary_markdown,
)

FILES = ("fig9.png", "fig9.svg", "learning_curves.png", "learning_curves.svg", "summary.csv", "summary.md",
         "deadlock_subkinds.csv", "claims.md", "claims.csv", "sweep.json")
# configuration fields worth naming in the tables' header (everything is in sweep.json)
HEADLINE_FIELDS = ("truss.geometry", "learning.R", "learning.G", "learning.sequence", "rules.firing", "rules.rule_set",
                   "iteration.deadlock_period", "space.bay_capacity", "convergence.window",
                   "convergence.tolerance", "convergence.max_iterations")


@dataclass(frozen=True)
class Report:
    """What a report computed and where it wrote it."""

    selection: Selection
    summary: pd.DataFrame
    claims: list[claim_checks.ClaimResult]
    files: list[Path]


def check_output(out: Path) -> Path:
    """Refuse an ``out`` that is a file, creating nothing: checked before the database is read."""
    if out.exists() and not out.is_dir():
        raise ReportError(f"--out {out} is a file, not a directory")
    return out


def prepare_output(out: Path) -> Path:
    """Create ``out`` (and parents) if needed; refuse a file or a directory we cannot write into."""
    check_output(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReportError(f"cannot create the output directory {out}: {exc.strerror}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise ReportError(f"cannot write into the output directory {out}: permission denied")
    return out


def select(url: Target, sweep_id: int | None = None, where: Mapping[str, Any] | None = None,
           window: int | None = None, tolerance: float | None = None) -> Selection:
    """The runs a report is about; with ``window``/``tolerance``, convergence re-decided post hoc."""
    selection = load_selection(url, sweep_id=sweep_id, where=where)
    if window is not None or tolerance is not None:
        defaults = ConvergenceConfig.model_fields  # a run stored without the field ran with its default
        window = int(selection.base.get("convergence.window", defaults["window"].default)) if window is None else window
        tolerance = (float(selection.base.get("convergence.tolerance", defaults["tolerance"].default))
                     if tolerance is None else tolerance)
        selection = post_hoc_convergence(selection, window, tolerance)
    return selection


def context_text(selection: Selection) -> str:
    """A few lines saying which runs and which configuration the tables describe."""
    runs = selection.runs
    sweep = (f"sweep {selection.sweep_id} {selection.sweep_name!r}" if selection.sweep_id is not None
             else "runs without a sweep")
    lines = [f"Data: {sweep}, {len(runs)} finished runs ({runs['method'].nunique()} methods × "
             f"{runs['hosv'].nunique()} team sizes × up to {int(runs.groupby(['method', 'hosv']).size().max())} "
             f"seeds)."]
    if selection.skipped:
        lines.append("Left out (not finished): " + ", ".join(f"{n} {s}" for s, n in sorted(selection.skipped.items()))
                     + ".")
    if selection.where:
        lines.append("Selected with: " + ", ".join(f"`{k} = {v}`" for k, v in selection.where.items()) + ".")
    period = sorted({int(p) for p in runs["deadlock_period"]})
    shown = []
    for key in HEADLINE_FIELDS:
        value = selection.base.get(key)
        if key == "iteration.deadlock_period" and value is None:
            value = f"unset → {', '.join(map(str, period))}"
        if key == "truss.geometry" and value is None:
            value = "warren"  # runs stored before the field existed
        shown.append(f"`{key} = {value}`")
    lines.append("Configuration: " + ", ".join(shown) + ".")
    if "censored" in runs:
        censored = int(runs["censored"].sum())
        lines.append(f"Convergence re-decided after the fact from the stored iterations (window "
                     f"{selection.base['convergence.window']}, tolerance {selection.base['convergence.tolerance']}); "
                     f"{censored} runs had stopped at the stored criterion before the new one could decide "
                     "(censored, counted as not converged).")
    return "\n".join(lines)


def figure_title(selection: Selection) -> str:
    """Which runs and which convergence criterion the figure shows."""
    base = selection.base
    window, tolerance = base.get("convergence.window"), base.get("convergence.tolerance")
    criterion = (f"{window} consecutive completed iterations with identical steps" if not tolerance
                 else f"{window} consecutive completed iterations within {100 * float(tolerance):g} %")
    name = f"sweep {selection.sweep_name!r}" if selection.sweep_name else "stored runs"
    return (f"Fig. 9 rerun: {name}, {len(selection.runs)} runs\n"
            f"converged = {criterion}, budget {base.get('convergence.max_iterations')} iterations")


def _sweep_json(selection: Selection) -> str:
    data = {"sweep_id": selection.sweep_id, "name": selection.sweep_name, "spec": selection.spec,
            "where": selection.where, "shared_configuration": selection.base,
            "runs": len(selection.runs), "skipped": selection.skipped}
    return json.dumps(data, indent=2, sort_keys=True, default=str) + "\n"


def _write_text(path: Path, text: str) -> Path:
    with path.open("w", encoding="utf-8", newline="\n") as handle:
        handle.write(text)
    return path


def write_report(url: Target, out: str | Path, *, sweep_id: int | None = None,
                 where: Mapping[str, Any] | None = None, window: int | None = None,
                 tolerance: float | None = None, curve_window: int = 25) -> Report:
    """Compute the summary and claims of one selection and write every file of :data:`FILES` to ``out``."""
    out = check_output(Path(out))
    selection = select(url, sweep_id, where, window, tolerance)  # a missing database: nothing created
    table = summarize(selection)
    results = claim_checks.evaluate(table)
    context = context_text(selection)
    prepare_output(out)
    files: list[Path] = []
    title = figure_title(selection)
    try:
        files += figures.save(figures.fig9(table, selection.runs, title), out / "fig9")
        data = figures.curves(selection.runs, selection.iterations, curve_window)
        files += figures.save(figures.learning_curves(data, curve_window), out / "learning_curves")
        table.to_csv(out / "summary.csv", index=False, float_format="%.6g", lineterminator="\n")
        files.append(out / "summary.csv")
        subkinds = deadlock_subkinds(url, selection)
        files.append(_write_text(out / "summary.md", f"# Summary per method × HOSVs\n\n{context}\n\n"
                                 f"{summary_markdown(table)}\n## Deadlocks by kind and sub-kind\n\n"
                                 f"{subkinds_markdown(subkinds)}"))
        subkinds.to_csv(out / "deadlock_subkinds.csv", index=False, float_format="%.6g", lineterminator="\n")
        files.append(out / "deadlock_subkinds.csv")
        files.append(_write_text(out / "claims.md", claim_checks.claims_markdown(results, context)))
        claim_checks.claims_frame(results).to_csv(out / "claims.csv", index=False, lineterminator="\n")
        files.append(out / "claims.csv")
        files.append(_write_text(out / "sweep.json", _sweep_json(selection)))
    except OSError as exc:
        raise ReportError(f"cannot write the report into {out}: {exc.strerror or exc}") from None
    return Report(selection, table, results, files)
