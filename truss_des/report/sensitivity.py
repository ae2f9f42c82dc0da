"""Where the paper's claims hold: the four claims of Fig. 9 under alternative readings of the model.

docs/model.md lists the choices the paper leaves open ("open choice N") and gives our defaults. Each
alternative here changes one of them and is one sweep (``results/sensitivity/configs/NAME.toml``, 5
methods x 5, 7 and 10 HOSVs x the first 3 seeds of the paper preset = 45 runs; ``NAME_full``: the whole
paper grid, 150 runs) stored in ``DB_DIR/NAME.db``; ``A+B`` rows combine two changes. The
baseline is the paper preset's database (``DB_DIR/paper.db``), read twice: restricted to the same 45
grid points and seeds (common random numbers: replicate r has the same seed in every sweep), and
whole (150 runs). The convergence criterion is not rerun: it only decides when a run stops, so it is
re-decided from the stored iterations (:func:`truss_des.report.summary.post_hoc_convergence`), and
the few runs that had stopped before the new criterion could decide are re-simulated in memory
(:func:`resolve_censored`; runs are deterministic, and the replay is checked against the stored
iterations).

``python -m truss_des.report.sensitivity --dbs DB_DIR --out results/sensitivity`` writes
``sensitivity.csv``, ``sensitivity.md``, ``sensitivity.png``/``.svg`` (verdict heat map) and, per
alternative, ``NAME/summary.csv``, ``NAME/summary.md`` and ``NAME/claims.md``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from truss_des.config import Config, ConvergenceConfig, build_config
from truss_des.errors import EXIT_DATABASE, EXIT_USAGE, StoreError
from truss_des.report import claims as claim_checks
from truss_des.report import figures
from truss_des.report.report import context_text, prepare_output
from truss_des.report.summary import (
    ReportError,
    Selection,
    load_selection,
    post_hoc_convergence,
    summarize,
    summary_markdown,
)
from truss_des.sim.learner import LearningRun
from truss_des.vocabulary import METHODS
from truss_des.sweep.seeds import replicate_seed

SUBSET_HOSV = (5, 7, 10)
SUBSET_REPLICATES = 3
TOLERANT = (10, 0.2)

# the defaults the descriptions below compare with, read from the configuration models, not copied
_DEFAULT = Config()
_WINDOW = ConvergenceConfig.model_fields["window"].default
_TOLERANCE = ConvergenceConfig.model_fields["tolerance"].default
_DEFAULT_CRITERION = (f"{_WINDOW} identical" if not _TOLERANCE
                      else f"{_WINDOW} within {100 * _TOLERANCE:g} %")


@dataclass(frozen=True)
class Alternative:
    """One row of the sensitivity table: which database, which runs, which convergence criterion."""

    name: str
    description: str
    db: str
    subset: bool = False
    window: int | None = None
    tolerance: float | None = None


ALTERNATIVES: tuple[Alternative, ...] = (
    Alternative("default", "every open choice at its default (reduced grid)", "paper.db", subset=True),
    Alternative("default_full", "every open choice at its default (full paper preset, 150 runs)", "paper.db"),
    Alternative("deadlock_period_20", f"iteration.deadlock_period = 20 (default: {_DEFAULT.deadlock_period})", "deadlock_period_20.db"),
    Alternative("deadlock_period_60", f"iteration.deadlock_period = 60 (default: {_DEFAULT.deadlock_period})", "deadlock_period_60.db"),
    Alternative("bay_capacity_4", f"space.bay_capacity = 4 (default: {_DEFAULT.space.bay_capacity})", "bay_capacity_4.db"),
    Alternative("firing_decision_point", f"rules.firing = decision_point (default: {_DEFAULT.rules.firing})",
                "firing_decision_point.db"),
    Alternative("firing_decision_point_full", "rules.firing = decision_point (full paper grid, 150 runs)",
                "firing_decision_point_full.db"),
    Alternative("sequence_choices", f"learning.sequence = choices (default: {_DEFAULT.learning.sequence})", "sequence_choices.db"),
    Alternative("sequence_choices_full", "learning.sequence = choices (full paper grid, 150 runs)",
                "sequence_choices_full.db"),
    Alternative("convergence_tolerant", f"convergence: 10 completed iterations within 20 % (default: {_DEFAULT_CRITERION}; "
                "post hoc, reduced grid)", "paper.db", subset=True, window=TOLERANT[0], tolerance=TOLERANT[1]),
    Alternative("convergence_tolerant_full", "convergence: 10 completed iterations within 20 % (post hoc, full "
                "paper preset)", "paper.db", window=TOLERANT[0], tolerance=TOLERANT[1]),
    Alternative("G_0.25", f"learning.G = 0.25 (default: {_DEFAULT.learning.G})", "G_0.25.db"),
    Alternative("G_0.75", f"learning.G = 0.75 (default: {_DEFAULT.learning.G})", "G_0.75.db"),
    # two changes at once: the alternatives under which (c)-(e) converge at all, with the tolerant criterion
    Alternative("firing_decision_point_full+tolerant", "rules.firing = decision_point and the tolerant criterion "
                "(post hoc, full paper grid)", "firing_decision_point_full.db", window=TOLERANT[0],
                tolerance=TOLERANT[1]),
    Alternative("sequence_choices_full+tolerant", "learning.sequence = choices and the tolerant criterion "
                "(post hoc, full paper grid)", "sequence_choices_full.db", window=TOLERANT[0],
                tolerance=TOLERANT[1]),
)

SHORT_CLAIMS = ("1. (a), (b) never\nescape deadlock", "2. (c), (d), (e)\ncomplete the truss",
                "3. (d), (e) < half the\niterations of (c)", "4. (e) fewest steps\nand iterations")
VERDICT_COLORS = {claim_checks.REPRODUCED: "#4daf4a", claim_checks.PARTLY: "#fdd04a",
                  claim_checks.NOT_REPRODUCED: "#e8705f", claim_checks.NOT_TESTED: "#d9d9d9"}


def restrict(selection: Selection, hosv: Sequence[int] = SUBSET_HOSV,
             replicates: int = SUBSET_REPLICATES) -> Selection:
    """The runs at the given team sizes whose seed is one of the first ``replicates`` of the sweep."""
    root = int((selection.spec or {}).get("root_seed", 0))
    seeds = {replicate_seed(root, r) for r in range(replicates)}
    runs = selection.runs[selection.runs["hosv"].isin(list(hosv)) & selection.runs["seed"].isin(seeds)]
    iterations = selection.iterations[selection.iterations["run_id"].isin(runs["id"])]
    return Selection(runs=runs.reset_index(drop=True), iterations=iterations.reset_index(drop=True),
                     sweep_id=selection.sweep_id, sweep_name=selection.sweep_name, spec=selection.spec,
                     base=selection.base, skipped=selection.skipped, where=selection.where)


def resolve_censored(selection: Selection, window: int, tolerance: float) -> tuple[Selection, int]:
    """Re-simulate in memory every run marked ``censored`` under the new convergence criterion.

    A run is a function of its configuration and the criterion only decides when it stops, so the
    replay repeats the stored iterations exactly (checked) and then goes on until the new criterion
    or the budget. Returns the updated selection and how many runs were replayed.
    """
    runs = selection.runs.copy()
    stored = {int(k): g for k, g in selection.iterations.groupby("run_id")}
    replayed = 0
    for index in runs.index[runs["censored"].astype(bool)]:
        config_data = dict(runs.at[index, "config"])
        config_data["convergence"] = {**config_data["convergence"], "window": window, "tolerance": tolerance}
        learning = LearningRun(build_config(config_data))
        before = stored.get(int(runs.at[index, "id"]))
        for record in learning:
            k = record.number - 1
            if before is not None and k < len(before):
                expected = (before["outcome"].iloc[k], int(before["steps"].iloc[k]))
                if (record.outcome.value, record.steps) != expected:
                    raise ReportError(f"run {runs.at[index, 'id']} does not replay as stored at iteration "
                                      f"{record.number}: the model changed since the database was written")
        summary = learning.summary()
        runs.at[index, "converged"] = summary.converged
        runs.at[index, "convergence_iteration"] = summary.convergence_iteration
        runs.at[index, "learned_steps"] = summary.learned_steps
        runs.at[index, "iterations"] = summary.iterations
        runs.at[index, "completed_iterations"] = summary.completed_iterations
        runs.at[index, "censored"] = False
        replayed += 1
    resolved = Selection(runs=runs, iterations=selection.iterations, sweep_id=selection.sweep_id,
                         sweep_name=selection.sweep_name, spec=selection.spec, base=selection.base,
                         skipped=selection.skipped, where=selection.where)
    return resolved, replayed


def evaluate_alternative(alternative: Alternative, dbs: Path) -> tuple[Selection, pd.DataFrame, list, int]:
    """The selection, summary table, claim results and number of replayed runs of one alternative."""
    path = dbs / alternative.db
    if not path.exists():
        raise StoreError(f"no database {path} for alternative {alternative.name!r}; run results/sensitivity/run.sh")
    selection = load_selection(path)
    if alternative.subset:
        selection = restrict(selection)
    replayed = 0
    if alternative.window is not None:
        selection = post_hoc_convergence(selection, alternative.window, float(alternative.tolerance or 0.0))
        selection, replayed = resolve_censored(selection, alternative.window, float(alternative.tolerance or 0.0))
    table = summarize(selection)
    return selection, table, claim_checks.evaluate(table), replayed


def sensitivity_frame(rows: list[dict]) -> pd.DataFrame:
    return pd.DataFrame(rows)


def heatmap(frame: pd.DataFrame) -> Figure:
    """Alternatives (rows) x claims (columns), coloured by verdict, with cells holding / checked."""
    with matplotlib.rc_context(figures.RC):
        n = len(frame)
        fig = Figure(figsize=(10.5, 0.42 * n + 1.6), layout="constrained")
        ax = fig.subplots()
        for i, row in enumerate(frame.itertuples(index=False)):
            for j in range(1, 5):
                verdict = getattr(row, f"claim{j}")
                ax.add_patch(Rectangle((j - 1, i), 1, 1, facecolor=VERDICT_COLORS[verdict],
                                                          edgecolor="white", linewidth=1.5))
                ax.text(j - 0.5, i + 0.5, f"{verdict}\n{getattr(row, f'claim{j}_cells')}", ha="center",
                        va="center", fontsize=7)
        ax.set_xlim(0, 4)
        ax.set_ylim(n, 0)
        ax.set_xticks([k + 0.5 for k in range(4)], SHORT_CLAIMS, fontsize=8)
        ax.xaxis.tick_top()
        ax.set_yticks([i + 0.5 for i in range(n)], [f"{r.alternative} ({r.runs} runs)" for r in frame.itertuples()])
        ax.tick_params(length=0)
        for side in ax.spines.values():
            side.set_visible(False)
        fig.suptitle("Where the claims of Fig. 9 hold (cells: claim holds in k of n cells checked)")
        return fig


def _markdown(frame: pd.DataFrame, notes: list[str]) -> str:
    lines = ["# Sensitivity: where the claims of Fig. 9 hold", "",
             "Each row changes one open choice of the model (docs/model.md, \"The open choices\") and reruns the "
             "paper's experiment on a reduced grid — methods (a)–(e) × 5, 7, 10 HOSVs × the first 3 seeds of the "
             "paper preset (45 runs, the same seeds in every row) — except the `_full` rows, which use the whole "
             "paper preset (150 runs). Verdicts and cells as in `results/paper/claims.md`: *reproduced* = holds "
             "in every cell checked, *partly* = in some, *not reproduced* = in none; `k/n` = cells holding / "
             "checked. Regenerate: `results/sensitivity/run.sh` (commands in that file).", "",
             "| alternative | change | runs | converged runs | 1. (a),(b) never escape | 2. (c),(d),(e) complete | "
             "3. (d),(e) < ½ iterations of (c) | 4. (e) fewest steps & iterations |",
             "|---|---|---|---|---|---|---|---|"]
    for r in frame.itertuples(index=False):
        cells = " | ".join(f"{getattr(r, f'claim{j}')} ({getattr(r, f'claim{j}_cells')})" for j in range(1, 5))
        lines.append(f"| {r.alternative} | {r.description} | {r.runs} | {r.converged_runs} | {cells} |")
    lines += ["", "Converged runs per method (all team sizes of the row):", "",
              "| alternative | (a) | (b) | (c) | (d) | (e) |", "|---|---|---|---|---|---|"]
    for r in frame.itertuples(index=False):
        lines.append(f"| {r.alternative} | " + " | ".join(getattr(r, f"converged_{m}") for m in METHODS) + " |")
    lines += ["", "## Notes", ""] + [f"- {note}" for note in notes] + [""]
    lines += ["Each alternative's summary table and claim-by-claim cells are in its own directory "
              "(`NAME/summary.md`, `NAME/claims.md`).", ""]
    return "\n".join(lines)


def run(dbs: Path, out: Path, alternatives: Sequence[Alternative] = ALTERNATIVES) -> pd.DataFrame:
    """Evaluate every alternative and write the sensitivity table, heat map and per-alternative tables."""
    out = prepare_output(out)
    rows, notes = [], []
    for alternative in alternatives:
        try:
            selection, table, results, replayed = evaluate_alternative(alternative, dbs)
        except ReportError as exc:
            raise ReportError(f"{alternative.name} ({alternative.db}): {exc}") from None
        target = prepare_output(out / alternative.name)
        context = context_text(selection)
        table.to_csv(target / "summary.csv", index=False, float_format="%.6g", lineterminator="\n")
        (target / "summary.md").write_text(f"# {alternative.name}: {alternative.description}\n\n{context}\n\n"
                                           f"{summary_markdown(table)}", encoding="utf-8")
        (target / "claims.md").write_text(claim_checks.claims_markdown(results, context), encoding="utf-8")
        row = {"alternative": alternative.name, "description": alternative.description,
               "runs": len(selection.runs), "converged_runs": int(table["converged"].sum())}
        for result in results:
            row[f"claim{result.number}"] = result.verdict
            row[f"claim{result.number}_cells"] = f"{result.holding}/{len(result.cells)}"
        for method in METHODS:
            part = table[table["method"] == method]
            row[f"converged_{method}"] = f"{int(part['converged'].sum())}/{int(part['runs'].sum())}"
        rows.append(row)
        if replayed:
            notes.append(f"{alternative.name}: {replayed} runs had stopped at the stored criterion before the "
                         "new one could decide; they were re-simulated in memory (replay checked against the "
                         "stored iterations)")
        for result in results:
            if result.note:
                notes.append(f"{alternative.name}, claim {result.number}: {result.note}")
    frame = sensitivity_frame(rows)
    frame.to_csv(out / "sensitivity.csv", index=False, lineterminator="\n")
    (out / "sensitivity.md").write_text(_markdown(frame, notes), encoding="utf-8")
    figures.save(heatmap(frame), out / "sensitivity")
    return frame


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m truss_des.report.sensitivity", description=__doc__.split("\n")[0])
    parser.add_argument("--dbs", type=Path, required=True, help="directory holding paper.db and NAME.db per alternative")
    parser.add_argument("--out", type=Path, required=True, help="directory to write the tables and heat map into")
    parser.add_argument("--only", nargs="*", help="evaluate only these alternatives (names)")
    args = parser.parse_args(argv)
    chosen = [a for a in ALTERNATIVES if not args.only or a.name in args.only]
    try:
        frame = run(args.dbs, args.out, chosen)
    except StoreError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_DATABASE
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    print(frame[["alternative", "runs", "converged_runs", "claim1", "claim2", "claim3", "claim4"]].to_string(index=False))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
