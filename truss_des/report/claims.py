"""The paper's claims about Fig. 9 (sections 4.2 and 5.1), each a pure function of the summary table.

Each claim is checked *cell by cell* — a cell is one team size, or one method at one team size —
and the verdict counts the cells where it holds:

* ``reproduced`` — it holds in every cell;
* ``partly`` — it holds in at least one cell but not in all of them (for example for 5 and 6
  HOSVs but not for 7 to 10);
* ``not reproduced`` — it holds in no cell (or there is nothing to check it on).

A claim is ``not tested`` when a method it is about has no run in the selection (claim 1 needs (a) and
(b), claims 2 and 3 need (c), (d) and (e), claim 4 all five): its reason names what is missing, and its
cells are still listed. (The reproduction study applies the same rule per configuration.)

A cell whose data cannot decide the claim (a method missing from the sweep, or a mean cost that is
unknown because some runs never converged) counts as *not holding*: a claim is reproduced only
where the measurements show it. The cells, each with its numbers and why it holds or not, are part
of the result, so a verdict can always be traced back to the table.

The claims (numbered as in the issue; Fig. 9 and section 4.2 (i)-(iii), section 5.1):

1. (a) and (b) never get out of deadlock — cell (method, HOSVs) for a and b: no run converged.
2. (c), (d) and (e) complete the truss — cell (method, HOSVs) for c, d, e: every run converged.
3. (d) and (e) need less than half the iterations of (c) — cell HOSVs: every run of (d) and of (e)
   converged, and each one's mean iterations is below half of (c)'s mean, where (c)'s mean counts a
   run that did not converge at its budget (a lower bound, so "below half of it" is a proof).
4. (e) finds the fewest steps with the fewest iterations — cell HOSVs: every run of (e) converged;
   its mean learned steps is no more than any other method's (a method with no converged run found
   no solution and counts as worse); and its mean iterations is no more than any other method's
   mean with non-converged runs counted at their budget.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import pandas as pd

from truss_des.vocabulary import METHODS

VERDICTS = ("reproduced", "partly", "not reproduced")
REPRODUCED, PARTLY, NOT_REPRODUCED = VERDICTS
NOT_TESTED = "not tested"  # a method the claim is about was never run
# the methods each claim is about: without a run of every one of them it is not tested
CLAIM_METHODS = {1: ("a", "b"), 2: ("c", "d", "e"), 3: ("c", "d", "e"), 4: METHODS}


@dataclass(frozen=True)
class Cell:
    """One place a claim is checked: whether it holds there, the numbers, and why."""

    label: str
    holds: bool
    measured: str
    why: str


@dataclass(frozen=True)
class ClaimResult:
    """A claim's verdict, the reason in one sentence, and every cell it was decided from."""

    number: int
    claim: str
    source: str
    verdict: str
    reason: str
    cells: tuple[Cell, ...]
    note: str = ""

    @property
    def holding(self) -> int:
        return sum(cell.holds for cell in self.cells)


CLAIMS = {
    1: ("(a) and (b) never get out of deadlock (no converged run)", "§4.2 (i), §5.1.1"),
    2: ("(c), (d) and (e) complete the truss (every run converges)", "§4.2 (i), §5.1.1"),
    3: ("(d) and (e) need less than half the iterations of (c)", "§4.2 (ii), §5.1.2"),
    4: ("(e) finds the fewest steps with the fewest iterations", "§4.2 (iii), §5.1.3"),
}


def verdict_of(cells: Sequence[Cell]) -> str:
    """reproduced if every cell holds, not reproduced if none does (or there are none), else partly."""
    holding = sum(cell.holds for cell in cells)
    if cells and holding == len(cells):
        return REPRODUCED
    return PARTLY if holding else NOT_REPRODUCED


def _row(table: pd.DataFrame, method: str, hosv: int) -> pd.Series | None:
    found = table[(table["method"] == method) & (table["hosv"] == hosv)]
    return None if found.empty else found.iloc[0]


def _team_sizes(table: pd.DataFrame) -> list[int]:
    return sorted(int(h) for h in table["hosv"].unique())


def _f(value: float) -> str:
    return "—" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.1f}"


def _reason(cells: Sequence[Cell], unit: str) -> str:
    holding = [c.label for c in cells if c.holds]
    failing = [c for c in cells if not c.holds]
    if not cells:
        return f"nothing to check: the summary has no {unit}"
    if not failing:
        return f"holds in all {len(cells)} {unit}"
    shown = "; ".join(f"{c.label}: {c.why}" for c in failing[:4]) + ("; …" if len(failing) > 4 else "")
    if not holding:
        return f"holds in none of the {len(cells)} {unit} — {shown}"
    return f"holds in {len(holding)} of {len(cells)} {unit} ({', '.join(holding)}); not in — {shown}"


def _result(number: int, cells: list[Cell], unit: str, note: str = "") -> ClaimResult:
    claim, source = CLAIMS[number]
    return ClaimResult(number, claim, source, verdict_of(cells), _reason(cells, unit), tuple(cells), note)


def _converged_text(row: pd.Series) -> str:
    return f"{int(row.converged)}/{int(row.runs)} converged, {_f(100 * row.completion_rate)} % of iterations completed"


# -- the four claims --------------------------------------------------------------------------------

def claim_no_escape(table: pd.DataFrame) -> ClaimResult:
    """Claim 1: (a) and (b) have no converged run, at any team size."""
    cells = []
    for method in ("a", "b"):
        for hosv in _team_sizes(table):
            row = _row(table, method, hosv)
            label = f"({method}) {hosv} HOSVs"
            if row is None or row.runs == 0:
                cells.append(Cell(label, False, "no runs", f"no runs of ({method})"))
                continue
            holds = int(row.converged) == 0
            why = "no run converged" if holds else f"{int(row.converged)} of {int(row.runs)} runs converged"
            cells.append(Cell(label, holds, _converged_text(row), why))
    others = table[table["method"].isin(["c", "d", "e"])]
    note = ""
    if not others.empty and int(others["converged"].sum()) == 0:
        note = ("no run of (c), (d) or (e) converged either, so 'no converged run' does not set (a) and (b) apart "
                "here: the contrast the paper draws is not shown")
    return _result(1, cells, "method × team-size cells", note)


def claim_complete(table: pd.DataFrame) -> ClaimResult:
    """Claim 2: every run of (c), (d) and (e) converges, at every team size."""
    cells = []
    for method in ("c", "d", "e"):
        for hosv in _team_sizes(table):
            row = _row(table, method, hosv)
            label = f"({method}) {hosv} HOSVs"
            if row is None or row.runs == 0:
                cells.append(Cell(label, False, "no runs", f"no runs of ({method})"))
                continue
            holds = int(row.converged) == int(row.runs)
            why = "every run converged" if holds else f"only {int(row.converged)} of {int(row.runs)} runs converged"
            cells.append(Cell(label, holds, _converged_text(row), why))
    return _result(2, cells, "method × team-size cells")


def _exact_cost(row: pd.Series | None, method: str) -> tuple[float | None, str]:
    """A method's mean iterations when every run converged (so the mean is known), else why not."""
    if row is None or row.runs == 0:
        return None, f"no runs of ({method})"
    if int(row.converged) < int(row.runs):
        return None, f"({method}) converged in {int(row.converged)}/{int(row.runs)} runs, so its mean cost is unknown"
    return float(row.iterations_mean), ""


def claim_half_iterations(table: pd.DataFrame) -> ClaimResult:
    """Claim 3: mean iterations of (d) and of (e) below half of (c)'s, per team size."""
    cells = []
    for hosv in _team_sizes(table):
        label = f"{hosv} HOSVs"
        c = _row(table, "c", hosv)
        if c is None or c.runs == 0:
            cells.append(Cell(label, False, "no runs of (c)", "no runs of (c)"))
            continue
        half = float(c.iterations_bound) / 2
        bound_note = "" if int(c.converged) == int(c.runs) else " (lower bound: non-converged runs at the budget)"
        measured = [f"(c) {_f(c.iterations_bound)}{bound_note}"]
        problems = []
        for method in ("d", "e"):
            cost, why = _exact_cost(_row(table, method, hosv), method)
            if cost is None:
                measured.append(f"({method}) —")
                problems.append(why)
                continue
            measured.append(f"({method}) {_f(cost)}")
            if not cost < half:
                problems.append(f"({method}) {_f(cost)} is not below half of (c), {_f(half)}")
        text = "mean iterations " + ", ".join(measured)
        why = "; ".join(problems) if problems else f"both below half of (c), {_f(half)}"
        cells.append(Cell(label, not problems, text, why))
    return _result(3, cells, "team sizes")


def claim_e_best(table: pd.DataFrame) -> ClaimResult:
    """Claim 4: (e) has the fewest mean learned steps and the fewest mean iterations, per team size."""
    cells = []
    for hosv in _team_sizes(table):
        label = f"{hosv} HOSVs"
        e = _row(table, "e", hosv)
        cost, why = _exact_cost(e, "e")
        if cost is None:
            measured = "no runs of (e)" if e is None else _converged_text(e)
            cells.append(Cell(label, False, measured, why))
            continue
        others = table[(table["hosv"] == hosv) & (table["method"] != "e") & (table["runs"] > 0)]
        problems = []
        for other in others.itertuples(index=False):
            if int(other.converged) > 0 and not e.steps_mean <= other.steps_mean:
                problems.append(f"({other.method}) needs fewer steps, {_f(other.steps_mean)} < {_f(e.steps_mean)}")
            if not cost <= other.iterations_bound:
                problems.append(f"({other.method}) needs fewer iterations, "
                                f"{_f(other.iterations_bound)} < {_f(cost)}")
        rivals = ", ".join(f"({o.method}) {_f(o.steps_mean)} / {_f(o.iterations_bound)}"
                           for o in others.itertuples(index=False))
        measured = f"steps / iterations: (e) {_f(e.steps_mean)} / {_f(cost)}; {rivals}"
        why = "; ".join(problems) if problems else "fewest steps and fewest iterations"
        cells.append(Cell(label, not problems, measured, why))
    return _result(4, cells, "team sizes")


CHECKS: tuple[Callable[[pd.DataFrame], ClaimResult], ...] = (
    claim_no_escape, claim_complete, claim_half_iterations, claim_e_best)


def missing_methods(number: int, table: pd.DataFrame) -> list[str]:
    """The methods claim ``number`` is about that have no run in the summary ``table``."""
    present = set(table.loc[table["runs"] > 0, "method"]) if not table.empty else set()
    return [m for m in CLAIM_METHODS[number] if m not in present]


def _names(methods: Sequence[str]) -> str:
    named = [f"({m})" for m in methods]
    return named[0] if len(named) == 1 else ", ".join(named[:-1]) + f" or {named[-1]}"


def not_tested(result: ClaimResult, missing: Sequence[str]) -> ClaimResult:
    """``result`` marked not tested, its reason naming the methods that were never run."""
    about = ", ".join(f"({m})" for m in CLAIM_METHODS[result.number])
    reason = (f"not tested: the runs include no run of {_names(missing)} (the claim is about {about}); "
              f"sweep {'it' if len(missing) == 1 else 'them'} too to test it")
    return replace(result, verdict=NOT_TESTED, reason=reason, note="")


def evaluate(table: pd.DataFrame) -> list[ClaimResult]:
    """All four claims, in order, from a summary table (:func:`truss_des.report.summary.summarize`); a
    claim whose methods are not all in the table is :data:`NOT_TESTED`."""
    results = []
    for check in CHECKS:
        result = check(table)
        missing = missing_methods(result.number, table)
        results.append(not_tested(result, missing) if missing else result)
    return results


def claims_frame(results: Sequence[ClaimResult]) -> pd.DataFrame:
    """One row per claim: number, claim, verdict, cells holding / checked, reason."""
    return pd.DataFrame([{"claim": r.number, "text": r.claim, "verdict": r.verdict, "holding": r.holding,
                          "cells": len(r.cells), "reason": r.reason, "note": r.note} for r in results])


def claims_markdown(results: Sequence[ClaimResult], context: str = "") -> str:
    """``claims.md``: the verdict table, the definition of the verdicts, then every claim's cells."""
    lines = ["# The paper's claims about Fig. 9, checked", ""]
    if context:
        lines += [context.rstrip(), ""]
    lines += ["| # | claim (paper) | verdict | cells holding | reason |", "|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r.number} | {r.claim} ({r.source}) | **{r.verdict}** | {r.holding}/{len(r.cells)} | "
                     f"{r.reason} |")
    lines += ["", "Verdicts: **reproduced** — the claim holds in every cell it is checked in; **partly** — in at "
              "least one cell but not all; **not reproduced** — in none. A cell is one team size (claims 3, 4) or "
              "one method at one team size (claims 1, 2); a cell whose numbers cannot decide the claim (missing "
              "method, or a mean cost unknown because some runs did not converge) counts as not holding. "
              "Exact rules: `truss_des/report/claims.py`."
              + (" **not tested** — a method the claim is about was never run (the reason names it)."
                 if any(r.verdict == NOT_TESTED for r in results) else ""), ""]
    for r in results:
        lines += [f"## {r.number}. {r.claim}", "", f"Paper: {r.source}. Verdict: **{r.verdict}** — {r.reason}.", ""]
        if r.note:
            lines += [f"Note: {r.note}.", ""]
        lines += ["| cell | holds | measured | why |", "|---|---|---|---|"]
        lines += [f"| {c.label} | {'yes' if c.holds else 'no'} | {c.measured} | {c.why} |" for c in r.cells]
        lines.append("")
    return "\n".join(lines)
