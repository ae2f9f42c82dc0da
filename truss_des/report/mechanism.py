"""The mechanism behind the reproduction study's verdicts, in numbers from the mechanism views.

The study (:mod:`truss_des.report.study`) stores runs at trace level ``outcomes``: enough for the claims,
not for *why* they hold or fail. A small companion sweep at ``--trace full``
(the preset ``reproduction-mechanism``: every method × firing × sequence × zero-strength handling at 7
HOSVs, one seed, 200 iterations) answers that through the views of migration 0006
(docs/schema.md, *Views*):

* where the deadlock penalty lands: the share of the penalty of methods (a)-(e) that falls on real
  choices (firings with more than one matching rule) rather than on routine "stay"/"continue" rules,
  as the formula hands it out (``penalty``) and as it really changes strengths after clipping
  (``strength_lost``);
* saturation: of the rules fired in a completed iteration, the share that ended it at strength 1 (with
  R = 1 and clipping, one completion sets every fired rule to 1), and of those fired in a deadlocked
  one, the share that ended it at 0;
* freezing: the runs that reached an absorbing state, and when.

``python -m truss_des.report.mechanism --db mech.db --out results/reproduction/mechanism.md`` writes the
tables as markdown; every number is computed from the database.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import pandas as pd

from truss_des.config import LearningConfig
from truss_des.db import loaders
from truss_des.errors import EXIT_DATABASE, StoreError
from truss_des.report.summary import as_dict, flatten

READINGS = ("rules.firing", "learning.sequence", "learning.zero_strength")


def _runs(db: Any) -> pd.DataFrame:
    runs = loaders.load_runs(db, status="complete")
    if runs.empty:
        raise StoreError("the database holds no finished runs: run the mechanism sweep first")
    flats = [flatten(as_dict(c)) for c in runs["config"]]
    for reading in READINGS:
        runs[reading] = [flat.get(reading) for flat in flats]
    trained = LearningConfig.model_fields["learner"].default  # runs stored before the field learned
    runs["learner"] = [flat.get("learning.learner", trained) for flat in flats]
    return runs[runs["learner"] == trained]


def penalty_table(db: Any, runs: pd.DataFrame) -> pd.DataFrame:
    """Per firing mode × sequence × method: deadlocks, and the share of their penalty on real choices."""
    penalty = loaders.load_view(db, "deadlock_penalty", run_id=[int(i) for i in runs["id"]])
    merged = penalty.merge(runs[["id", "method", "rules.firing", "learning.sequence"]], left_on="run_id",
                           right_on="id")
    grouped = merged.groupby(["rules.firing", "learning.sequence", "method"], sort=True)
    table = grouped.agg(deadlocks=("iteration", "size"), penalty=("penalty", "sum"),
                        penalty_on_choices=("penalty_on_choices", "sum"), strength_lost=("strength_lost", "sum"),
                        strength_lost_on_choices=("strength_lost_on_choices", "sum")).reset_index()
    table["share_of_penalty_on_choices"] = table["penalty_on_choices"] / table["penalty"]
    lost = table["strength_lost"].where(table["strength_lost"] > 0)
    table["share_of_strength_lost_on_choices"] = table["strength_lost_on_choices"] / lost
    return table


def saturation_table(db: Any, runs: pd.DataFrame) -> pd.DataFrame:
    """Per firing mode × method: of the rules fired in an iteration, the share ending it at 1 (completed
    iterations) and at 0 (deadlocked ones)."""
    ids = [int(i) for i in runs["id"]]
    saturation = loaders.load_view(db, "rule_saturation", run_id=ids)
    outcomes = loaders.load_iterations(db, run_id=ids)[["run_id", "number", "outcome"]]
    merged = saturation.merge(outcomes, left_on=["run_id", "iteration"], right_on=["run_id", "number"])
    merged = merged.merge(runs[["id", "method", "rules.firing"]], left_on="run_id", right_on="id")
    rows = []
    for (firing, method), part in merged.groupby(["rules.firing", "method"], sort=True):
        done = part[part["outcome"] == "complete"]
        stuck = part[part["outcome"] == "deadlock"]
        rows.append({"rules.firing": firing, "method": method,
                     "completed_iterations": int(done[["run_id", "iteration"]].drop_duplicates().shape[0]),
                     "share_at_one_after_completion": done["at_one"].sum() / done["rules_fired"].sum()
                     if len(done) else float("nan"),
                     "deadlocked_iterations": int(stuck[["run_id", "iteration"]].drop_duplicates().shape[0]),
                     "share_at_zero_after_deadlock": stuck["at_zero"].sum() / stuck["rules_fired"].sum()
                     if len(stuck) else float("nan")})
    return pd.DataFrame(rows)


def frozen_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Per zero-strength handling × method: runs, frozen runs, the median iteration they froze at."""
    frozen_at = runs.get("frozen_at", pd.Series([None] * len(runs), index=runs.index))
    runs = runs.assign(frozen=frozen_at.notna(), frozen_at=frozen_at)
    grouped = runs.groupby(["learning.zero_strength", "method"], sort=True)
    return grouped.agg(runs=("id", "size"), frozen=("frozen", "sum"),
                       median_frozen_at=("frozen_at", "median")).reset_index()


def _markdown(frame: pd.DataFrame) -> str:
    shown = frame.copy()
    for name in shown.columns:
        if shown[name].dtype.kind == "f":
            shown[name] = shown[name].map(lambda v: "—" if pd.isna(v) else f"{v:.3g}")
    header = "| " + " | ".join(map(str, shown.columns)) + " |"
    rule = "|" + "---|" * len(shown.columns)
    return "\n".join([header, rule] + ["| " + " | ".join(map(str, row)) + " |" for row in shown.itertuples(index=False)])


def mechanism_text(db: Any) -> str:
    runs = _runs(db)
    penalty, saturation, frozen = penalty_table(db, runs), saturation_table(db, runs), frozen_table(runs)
    every_all = penalty[(penalty["rules.firing"] == "every_step") & (penalty["learning.sequence"] == "all")]
    cde = every_all[every_all["method"].isin(["c", "d", "e"])]
    lines = [
        "# The mechanism in numbers", "",
        f"From {len(runs)} runs stored with `--trace full` (`truss-des sweep --preset reproduction-mechanism`: every "
        "method × firing mode × sequence × zero-strength handling at 7 HOSVs, one seed, 200 iterations), through the views "
        "`deadlock_penalty`, `rule_saturation` and `frozen_runs` (docs/schema.md). Written by "
        "`python -m truss_des.report.mechanism`; every number is computed from that database.", "",
        "## Where the deadlock penalty lands", "",
        "Share of each method's deadlock penalty (the sum of the negative deltas of Eqs. 2-6) that falls on real "
        "choices — firings where more than one rule matched — rather than on single-candidate \"stay\" and "
        "\"continue\" rules, as handed out and as really taken after clipping:", "",
        _markdown(penalty[["rules.firing", "learning.sequence", "method", "deadlocks",
                           "share_of_penalty_on_choices", "share_of_strength_lost_on_choices"]]), "",
    ]
    if len(cde):
        low, high = cde["share_of_penalty_on_choices"].min(), cde["share_of_penalty_on_choices"].max()
        lines += [f"With every-step firing and the whole sequence reinforced, only {low:.0%}–{high:.0%} of the "
                  "penalty of (c), (d) and (e) lands on real choices: the rest hits routine rules, whose strength "
                  "changes no decision (a rule that is the only match fires anyway unless `zero_strength = \"stay\"`).",
                  ""]
    lines += ["## Saturation", "",
              "Of the rules fired in an iteration, the share that ended it at strength 1 after a completion, and at "
              "0 after a deadlock (R = 1 and clipping to [0, 1]):", "",
              _markdown(saturation), "",
              "## Freezing", "",
              "Runs that reached an absorbing state (an iteration that did not complete, drew no random number and "
              "changed no strength: every later one repeats it) and were stopped there:", "",
              _markdown(frozen), ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--db", required=True, help="database of the mechanism sweep (trace level full)")
    parser.add_argument("--out", required=True, type=Path, help="markdown file to write")
    args = parser.parse_args(argv)
    try:
        text = mechanism_text(args.db)
    except StoreError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_DATABASE
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text, encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
