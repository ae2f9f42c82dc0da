"""The claims of sections 4.2 and 5.1 are decided from the summary numbers alone.

Each test builds a summary table by hand — the paper's Fig. 9 with one or two numbers changed — and
checks the verdict and that the reason names the cell and the numbers that decided it.
"""

from __future__ import annotations

import math
from typing import Any

import pandas as pd
import pytest

from truss_des.report import claims
from truss_des.report.claims import NOT_REPRODUCED, PARTLY, REPRODUCED
from truss_des.report.summary import SUMMARY_COLUMNS

BUDGET = 100


def row(method: str, hosv: int, converged: int, steps: float = math.nan, iterations: float = math.nan,
        runs: int = 5) -> dict[str, Any]:
    """One summary row; non-converged runs count at the budget in ``iterations_bound``."""
    bound = (iterations * converged + BUDGET * (runs - converged)) / runs if converged else float(BUDGET)
    values: dict[str, Any] = {column: 0 for column in SUMMARY_COLUMNS}
    values.update(method=method, hosv=hosv, runs=runs, converged=converged,
                  steps_mean=steps if converged else math.nan, steps_std=math.nan,
                  iterations_mean=iterations if converged else math.nan, iterations_std=math.nan,
                  iterations_bound=bound, budget=BUDGET, iterations_total=BUDGET * runs,
                  completed_iterations=converged, completion_rate=converged / (BUDGET * runs))
    return values


SHAPE = {"a": (0, math.nan, math.nan), "b": (0, math.nan, math.nan), "c": (5, 40.0, 80.0),
         "d": (5, 38.0, 30.0), "e": (5, 35.0, 20.0)}


def paper_like(hosvs: tuple[int, ...] = (5, 6), **changes: dict[str, Any]) -> pd.DataFrame:
    """Every claim holds (the paper's Fig. 9), except for ``changes`` keyed "<method><hosv>"."""
    rows = []
    for method, (converged, steps, iterations) in SHAPE.items():
        for hosv in hosvs:
            args: dict[str, Any] = {"converged": converged, "steps": steps, "iterations": iterations}
            args.update(changes.get(f"{method}{hosv}", {}))
            rows.append(row(method, hosv, **args))
    return pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS))


def verdicts(table: pd.DataFrame) -> list[str]:
    return [result.verdict for result in claims.evaluate(table)]


def test_the_papers_outcome_reproduces_every_claim():
    assert verdicts(paper_like()) == [REPRODUCED] * 4


def test_a_converged_run_of_a_at_one_team_size_makes_claim_1_partly():
    result = claims.claim_no_escape(paper_like(a6={"converged": 2, "steps": 45.0, "iterations": 60.0}))
    assert result.verdict == PARTLY
    assert result.holding == 3 and len(result.cells) == 4
    assert "(a) 6 HOSVs: 2 of 5 runs converged" in result.reason


def test_claim_1_holds_vacuously_when_nothing_converges_and_the_note_says_so():
    nothing = {f"{m}{h}": {"converged": 0} for m in "cde" for h in (5, 6)}
    result = claims.claim_no_escape(paper_like(**nothing))
    assert result.verdict == REPRODUCED
    assert "does not set (a) and (b) apart" in result.note
    assert claims.claim_complete(paper_like(**nothing)).verdict == NOT_REPRODUCED


def test_claim_2_needs_every_run_of_c_d_e_to_converge():
    result = claims.claim_complete(paper_like(d5={"converged": 4}))
    assert result.verdict == PARTLY
    assert "(d) 5 HOSVs: only 4 of 5 runs converged" in result.reason


def test_claim_3_fails_where_d_needs_more_than_half_of_c():
    result = claims.claim_half_iterations(paper_like(d5={"iterations": 45.0}, d6={"iterations": 41.0}))
    assert result.verdict == NOT_REPRODUCED
    assert "(d) 45.0 is not below half of (c), 40.0" in result.reason
    cell = result.cells[0]
    assert "(c) 80.0" in cell.measured and "(e) 20.0" in cell.measured


def test_claim_3_is_partly_when_it_holds_for_one_team_size_only():
    result = claims.claim_half_iterations(paper_like(e6={"iterations": 50.0}))
    assert result.verdict == PARTLY
    assert [cell.holds for cell in result.cells] == [True, False]


def test_claim_3_accepts_a_c_that_never_converged_as_needing_at_least_the_budget():
    result = claims.claim_half_iterations(paper_like(c5={"converged": 0}, c6={"converged": 0}))
    assert result.verdict == REPRODUCED
    assert "lower bound" in result.cells[0].measured


def test_claim_3_cannot_hold_where_d_did_not_always_converge():
    result = claims.claim_half_iterations(paper_like(d5={"converged": 3}))
    assert not result.cells[0].holds
    assert "mean cost is unknown" in result.cells[0].why


def test_claim_4_fails_where_another_method_finds_fewer_steps():
    result = claims.claim_e_best(paper_like(d5={"steps": 30.0}, d6={"steps": 30.0}))
    assert result.verdict == NOT_REPRODUCED
    assert "(d) needs fewer steps, 30.0 < 35.0" in result.reason


def test_claim_4_fails_where_another_method_needs_fewer_iterations():
    result = claims.claim_e_best(paper_like(c6={"iterations": 10.0}))
    assert result.verdict == PARTLY
    assert "6 HOSVs: (c) needs fewer iterations" in result.reason


def test_missing_methods_count_as_not_holding_and_make_the_claim_not_tested():
    """A cell of a method never run does not hold; a claim about a method never run is 'not tested'
    (before issue 16 claim 4 read 'reproduced' here, with (a), (b) and (d) never run)."""
    only_ce = paper_like()
    only_ce = only_ce[only_ce["method"].isin(["c", "e"])]
    assert [check(only_ce).verdict for check in claims.CHECKS] == [NOT_REPRODUCED, PARTLY, NOT_REPRODUCED,
                                                                   REPRODUCED]
    assert "no runs of (d)" in claims.claim_half_iterations(only_ce).reason
    assert verdicts(only_ce) == [claims.NOT_TESTED] * 4
    assert [claims.missing_methods(n, only_ce) for n in range(1, 5)] == [["a", "b"], ["d"], ["d"], ["a", "b", "d"]]


@pytest.mark.parametrize("holding, verdict", [(2, REPRODUCED), (1, PARTLY), (0, NOT_REPRODUCED)])
def test_verdict_counts_the_cells_that_hold(holding, verdict):
    cells = [claims.Cell(str(k), k < holding, "", "") for k in range(2)]
    assert claims.verdict_of(cells) == verdict


def test_no_cells_is_not_reproduced():
    assert claims.verdict_of([]) == NOT_REPRODUCED


def test_claims_markdown_has_the_verdict_table_and_every_cell():
    text = claims.claims_markdown(claims.evaluate(paper_like(e6={"iterations": 50.0})))
    assert "| 3 | (d) and (e) need less than half the iterations of (c)" in text
    assert "**partly**" in text and "| 6 HOSVs | no |" in text
