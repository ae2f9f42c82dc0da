"""``truss-des report --study reproduction``: claims per configuration from constructed runs whose answer is
known, the untrained cell, the presets, and a real tiny sweep into SQLite reported end to end."""

from __future__ import annotations

import math
import sqlite3
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from typer.testing import CliRunner

from test_report_output import small_sweep
from truss_des.cli.main import app
from truss_des.config import MODEL_REVISION, tomllib
from truss_des.report import claims as claim_checks
from truss_des.report import study
from truss_des.report.claims import NOT_REPRODUCED, PARTLY, REPRODUCED
from truss_des.report.effects import NOT_TESTED
from truss_des.report.summary import load_selection, summarize
from truss_des.sweep import run_sweep
from truss_des.sweep.grid import build_spec, expand, load_preset

runner = CliRunner()
BUDGET = 100
FIRING, ZERO = "rules.firing", "learning.zero_strength"
# the paper's Fig. 9: (a), (b) never converge; (c) 80 iterations, (d) 30, (e) 20; (e) fewest steps
PAPER = {"a": None, "b": None, "c": (80, 40.0), "d": (30, 38.0), "e": (20, 35.0)}
# everything converges at 50 iterations, (e) not with the fewest steps: only claim 2 holds
FLAT = {"a": (50, 40.0), "b": (50, 40.0), "c": (50, 40.0), "d": (50, 40.0), "e": (50, 41.0)}


def run(ident: int, method: str, hosv: int, result: tuple[int, float] | None, readings: dict[str, Any],
        tolerant: tuple[int, float] | None | str = "same", trained: bool = True, completed: int | None = None
        ) -> dict[str, Any]:
    """One finished run as the study reads it (a row of ``runs`` plus the study's columns)."""
    at, steps = result if result is not None else (None, math.nan)
    tol = result if tolerant == "same" else tolerant
    return {"id": ident, "method": method if trained else "untrained", "trained": trained, "hosv": hosv,
            "seed": 0, "converged": result is not None, "convergence_iteration": at, "learned_steps": steps,
            "max_iterations": BUDGET, "best_steps": steps, "iterations": at or BUDGET,
            "completed_iterations": completed if completed is not None else (5 if result else 0),
            "deadlocks_a": 0, "deadlocks_b": 0, "deadlocks_c": 0, "deadlocks_other": 0, "step_caps": 0,
            "converged_tolerant": tol is not None, "convergence_iteration_tolerant": tol[0] if tol else None,
            "learned_steps_tolerant": tol[1] if tol else math.nan, "frozen_at": math.nan, **readings}


def constructed(drop: tuple[str, ...] = ()) -> study.StudyData:
    """Four configurations of two readings x methods a-e x 5 and 7 HOSVs, and untrained play per firing:

    * every_step + stay — the paper's Fig. 9: every claim holds;
    * decision_point + stay — the paper's, except that (c) never converges at 7 HOSVs under the strict
      criterion (claim 2 partly, claim 3 still holds: (c) at its budget), while it does under the tolerant;
    * every_step + uniform, decision_point + uniform — FLAT: only claim 2 holds.
    """
    rows, ident = [], 0
    for firing in ("every_step", "decision_point"):
        for zero in ("uniform", "stay"):
            shape = PAPER if zero == "stay" else FLAT
            for method, result in shape.items():
                if method in drop:
                    continue
                for hosv in (5, 7):
                    ident += 1
                    readings = {FIRING: firing, ZERO: zero}
                    if (firing, zero, method, hosv) == ("decision_point", "stay", "c", 7):
                        rows.append(run(ident, method, hosv, None, readings, tolerant=(80, 40.0)))
                    else:
                        rows.append(run(ident, method, hosv, result, readings))
        for hosv in (5, 7):
            ident += 1
            completed = 10 if firing == "every_step" else 30
            rows.append(run(ident, "e", hosv, None, {FIRING: firing, ZERO: "uniform"}, trained=False,
                            completed=completed))
    frame = pd.DataFrame(rows)
    order = {FIRING: ["every_step", "decision_point"], ZERO: ["uniform", "stay"]}
    spec = {"base": {"convergence": {"max_iterations": BUDGET, "window": 5, "tolerance": 0.0}},
            "grid": {"hosv": [5, 7], FIRING: order[FIRING]},
            "cases": [{"learning.method": list("abcde"), ZERO: order[ZERO]}, {"learning.learner": ["none"]}],
            "seeds": 1, "root_seed": 0}
    return study.StudyData(1, "reproduction", spec, frame, (FIRING, ZERO), (FIRING,), order, 10, 0.2)


def verdicts(claims: pd.DataFrame, configuration: str, criterion: str) -> list[str]:
    row = claims[claims["configuration"] == configuration].iloc[0]
    return [row[f"claim{n}_{criterion}"] for n in range(1, 5)]


def test_each_configurations_claims_are_decided_from_its_own_runs_under_both_criteria():
    claims = study.claims_frame(constructed())
    assert list(claims["configuration"]) == ["C1", "C2", "C3", "C4"]
    assert list(zip(claims[FIRING], claims[ZERO])) == [("every_step", "uniform"), ("every_step", "stay"),
                                                      ("decision_point", "uniform"), ("decision_point", "stay")]
    flat = [NOT_REPRODUCED, REPRODUCED, NOT_REPRODUCED, NOT_REPRODUCED]
    assert verdicts(claims, "C1", "strict") == flat == verdicts(claims, "C3", "tolerant")
    assert verdicts(claims, "C2", "strict") == [REPRODUCED] * 4 == verdicts(claims, "C2", "tolerant")
    assert verdicts(claims, "C4", "strict") == [REPRODUCED, PARTLY, REPRODUCED, REPRODUCED]
    assert verdicts(claims, "C4", "tolerant") == [REPRODUCED] * 4
    c4 = claims[claims["configuration"] == "C4"].iloc[0]
    assert (c4["claim2_strict_cells"], c4["claim2_tolerant_cells"]) == ("5/6", "6/6")
    assert not claims["claim1_strict_vacuous"].any()


def test_the_verdicts_are_those_of_claims_py_on_the_configurations_summary():
    data = constructed()
    runs = data.trained[(data.trained[FIRING] == "decision_point") & (data.trained[ZERO] == "stay")]
    expected = [r.verdict for r in claim_checks.evaluate(summarize(runs))]
    assert verdicts(study.claims_frame(data), "C4", "strict") == expected


def test_a_claim_whose_methods_are_missing_is_not_tested_not_refuted():
    claims = study.claims_frame(constructed(drop=("b",)))
    assert verdicts(claims, "C2", "strict") == [NOT_TESTED, REPRODUCED, REPRODUCED, NOT_TESTED]
    assert (claims["claim1_strict_cells"] == "").all()


def test_configurations_rows_carry_both_criteria_and_the_untrained_completion_of_the_same_cell():
    table = study.configurations_frame(constructed())
    assert len(table) == 4 * 5 * 2
    row = table[(table["configuration"] == "C4") & (table["method"] == "c") & (table["hosv"] == 7)].iloc[0]
    assert (row["converged_strict"], row["converged_tolerant"], row["iterations_mean_tolerant"]) == (0, 1, 80)
    assert math.isnan(row["iterations_mean"]) and math.isnan(row["frozen_runs"])  # not recorded by this database
    every = table[table[FIRING] == "every_step"]
    assert set(every["untrained_completion_pct"]) == {10.0} and set(every["untrained_runs"]) == {1}
    assert set(table.loc[table[FIRING] == "decision_point", "untrained_completion_pct"]) == {30.0}
    e = table[(table["configuration"] == "C2") & (table["method"] == "e") & (table["hosv"] == 5)].iloc[0]
    assert (e["completion_pct"], e["iterations_mean"], e["steps_mean"]) == (25.0, 20.0, 35.0)


def test_the_readme_says_which_configurations_reproduce_all_four_claims_and_what_they_share():
    data = constructed()
    claims = study.claims_frame(data)
    effects = study.effects_frame(data, claims)
    text = study.readme_text(data, study.configurations_frame(data), claims, effects, ["cmd"])
    assert ("Under the strict criterion (as stored), **1 of 4 configurations reproduce all four claims**: C2 "
            "(firing = every_step, zero_strength = stay)") in text
    assert "**2 of 4 configurations reproduce all four claims**" in text  # tolerant: C2 and C4
    assert "strict: reproduced in 2 of 4 configurations, partly in 0 — every one with zero_strength = stay" in text
    zero = effects[(effects["kind"] == "alone") & (effects["reading"] == ZERO) & (effects["claim"] == 1)]
    assert list(zero[["pairs", "flips", "up", "down"]].iloc[0]) == [2, 2, 2, 0]
    joint = effects[(effects["kind"] == "pair") & (effects["claim"] == 2) & (effects["criterion"] == "strict")]
    assert list(joint[["squares", "joint_only", "joint_at"]].iloc[0]) == [1, 1, "rules.firing=decision_point, "
                                                                                 "learning.zero_strength=stay"]
    assert "| firing × zero_strength | 2 | strict | 1 |" in text


def test_the_claims_map_has_a_row_per_configuration_and_the_readings_and_claims_as_columns():
    data = constructed()
    fig = study.claims_map(data, study.claims_frame(data))
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["C1", "C2", "C3", "C4"]
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert labels[:2] == ["firing", "zero strength"] and len(labels) == 2 + 8


# -- presets ----------------------------------------------------------------------------------------

def test_the_reproduction_preset_crosses_untrained_play_with_the_world_readings_only():
    runs = expand(build_spec(load_preset("reproduction")))
    assert len(runs) == (5 * 2 * 3 * 2 + 1) * 2 * 2 * 2 * 3 * 3 == 4392
    untrained = [r for r in runs if r.config.learning.learner == "none"]
    assert len(untrained) == 2 * 2 * 2 * 3 * 3
    assert {r.config.convergence.max_iterations for r in runs} == {1000}
    assert {r.config.space.bay_capacity for r in runs} == {3, 100}


def test_the_reproduction_preset_names_six_readings_methods_and_untrained_play():
    """Five binary readings and the three-valued zero-strength handling."""
    data = load_preset("reproduction")
    grid, cases = data["grid"], data["grid"]["cases"]
    assert grid["hosv"] == [5, 7, 10] and data["seeds"] == 3
    readings = {k: v for k, v in {**grid, **cases[0]}.items() if k not in ("hosv", "cases", "learning.method",
                                                                           "learning.learner")}
    assert len(readings) == 6 and sorted(len(v) for v in readings.values()) == [2, 2, 2, 2, 2, 3]
    assert readings["learning.zero_strength"] == ["uniform", "stay", "stay_if_choice"]
    assert cases[0]["learning.method"] == list("abcde") and cases[1] == {"learning.learner": ["none"]}


def test_the_smoke_preset_is_tiny_and_runs_on_todays_fields():
    runs = expand(build_spec(load_preset("reproduction-smoke")))
    assert len(runs) == 8 and {r.config.hosv for r in runs} == {5} and {r.config.method for r in runs} == {"a", "b"}
    assert {r.config.convergence.max_iterations for r in runs} == {30}


# -- a real sweep, end to end -----------------------------------------------------------------------

E2E = {"name": "reproduction-e2e", "seeds": 1,
       "convergence": {"max_iterations": 12, "window": 1, "tolerance": 0.0},
       "grid": {"hosv": [3], FIRING: ["every_step", "decision_point"],
                "cases": [{"learning.method": list("abcde"), "learning.sequence": ["all", "choices"]},
                          {"learning.method": ["e"], "learning.G": [0.25]}]}}


@pytest.fixture(scope="module")
def stored(tmp_path_factory) -> Path:
    db = tmp_path_factory.mktemp("study") / "repro.db"
    run_sweep(build_spec(E2E), str(db), executor="local")
    return db


@pytest.fixture(scope="module")
def reported(stored, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("out") / "reproduction"
    result = runner.invoke(app, ["report", "--db", str(stored), "--out", str(out), "--study", "reproduction"])
    assert result.exit_code == 0, result.output
    assert "configurations of 3 readings" in result.output
    return out


def db_runs(db: Path) -> pd.DataFrame:
    with sqlite3.connect(db) as connection:
        return pd.read_sql("SELECT * FROM runs", connection)


def test_the_study_writes_every_file(reported):
    names = {p.relative_to(reported).as_posix() for p in reported.rglob("*") if p.is_file()}
    assert names == {"README.md", "configurations.csv", "claims.csv", "effects.csv", "claims_map.png",
                     "claims_map.svg", "run.sh", "configs/reproduction-e2e.toml"}
    assert (reported / "run.sh").stat().st_mode & 0o111


def test_configurations_csv_holds_the_stored_numbers(stored, reported):
    table = pd.read_csv(reported / "configurations.csv")
    # readings: firing x sequence x G, present in 6 combinations (G = 0.25 only with method e, sequence all)
    assert len(table) == 2 * 2 * 5 + 2 and table["configuration"].nunique() == 6
    runs = db_runs(stored)
    for row in table.to_dict("records"):
        match = runs[(runs["firing"] == row[FIRING]) & (runs["method"] == row["method"]) & (runs["g"] == row["learning.G"])
                     & runs["config"].str.contains(f'"sequence": "{row["learning.sequence"]}"')]
        assert len(match) == 1, row
        stored_run = match.iloc[0]
        assert row["converged_strict"] == int(stored_run["converged"])
        assert row["completion_pct"] == pytest.approx(100 * stored_run["completed_iterations"] / stored_run["iterations"])
    assert table["untrained_runs"].eq(0).all()


def test_claims_csv_agrees_with_the_plain_report_of_the_same_runs(stored, reported):
    claims = pd.read_csv(reported / "claims.csv", keep_default_na=False)
    assert len(claims) == 6
    for row in claims[claims["learning.G"] == 0.5].to_dict("records"):
        selection = load_selection(stored, where={FIRING: row[FIRING], "learning.sequence": row["learning.sequence"],
                                                  "learning.G": 0.5})
        expected = [r.verdict for r in claim_checks.evaluate(summarize(selection))]
        assert [row[f"claim{n}_strict"] for n in range(1, 5)] == expected
    only_e = claims[claims["learning.G"] == 0.25]
    assert (only_e[[f"claim{n}_{c}" for n in range(1, 5) for c in ("strict", "tolerant")]] == NOT_TESTED).all().all()


def test_the_readme_is_honest_about_what_the_tiny_sweep_shows(reported):
    text = (reported / "README.md").read_text(encoding="utf-8")
    claims = pd.read_csv(reported / "claims.csv")
    every = int((claims[[f"claim{n}_strict" for n in range(1, 5)]] == REPRODUCED).all(axis=1).sum())
    if every == 0:
        assert "**no configuration reproduces all four claims**" in text
    else:
        assert f"**{every} of 6 configurations reproduce all four claims**" in text
    assert "reproduction-e2e" in text and "truss-des report --db repro.db" in text
    assert "The sweep has no untrained runs" in text
    # provenance, checked from the stored fingerprints (tests/test_results_current.py reads this sentence)
    assert f"Computed at model revision {MODEL_REVISION} (truss-des" in text and "**Stale:**" not in text


def test_the_same_database_gives_the_same_bytes_and_no_machine_path(stored, reported, tmp_path):
    again = tmp_path / "reproduction"
    result = runner.invoke(app, ["report", "--db", str(stored), "--out", str(again), "--study", "reproduction"])
    assert result.exit_code == 0, result.output
    for path in reported.rglob("*"):
        if path.is_file():
            assert path.read_bytes() == (again / path.relative_to(reported)).read_bytes(), path.name
            if path.suffix in (".md", ".csv", ".sh", ".toml"):
                assert str(reported.parent) not in path.read_text(encoding="utf-8")


def test_the_sweep_file_in_configs_plans_exactly_the_stored_runs(stored, reported):
    data = tomllib.loads((reported / "configs" / "reproduction-e2e.toml").read_text(encoding="utf-8"))
    assert {r.key for r in expand(build_spec(data))} == set(db_runs(stored)["run_key"])


def test_untrained_runs_are_found_in_the_stored_configuration_and_fill_the_untrained_columns(stored, tmp_path):
    """The G = 0.25 runs relabelled as untrained play, as a version with learning.learner stores them."""
    db = tmp_path / "untrained.db"
    with sqlite3.connect(stored) as source, sqlite3.connect(db) as target:
        source.backup(target)
        target.execute("UPDATE runs SET config = json_set(config, '$.learning.learner', 'none') WHERE g = 0.25")
    data = study.load_study(db)
    assert data.readings == (FIRING, "learning.sequence") and data.felt == (FIRING,)
    assert len(data.untrained) == 2
    table = study.configurations_frame(data)
    runs = db_runs(db).set_index("g")
    for firing, group in table.groupby(FIRING):
        untrained = runs[(runs.index == 0.25) & (runs["firing"] == firing)].iloc[0]
        expected = 100 * untrained["completed_iterations"] / untrained["iterations"]
        assert group["untrained_completion_pct"].tolist() == pytest.approx([expected] * len(group))
        assert set(group["untrained_runs"]) == {1}


# -- refusals ---------------------------------------------------------------------------------------

def test_a_missing_database_exits_3_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    result = runner.invoke(app, ["report", "--db", str(tmp_path / "missing.db"), "--out", str(out),
                                 "--study", "reproduction"])
    assert result.exit_code == 3 and "no database at" in result.output and not out.exists()
    assert "Traceback" not in result.output


def test_a_database_without_a_reproduction_sweep_exits_2_and_writes_nothing(tmp_path):
    db = small_sweep(tmp_path / "other.db")
    out = tmp_path / "out"
    result = runner.invoke(app, ["report", "--db", str(db), "--out", str(out), "--study", "reproduction"])
    assert result.exit_code == 2 and "holds no reproduction sweep" in result.output and "'report-test'" in result.output
    assert not out.exists()
    result = runner.invoke(app, ["report", "--db", str(db), "--out", str(out), "--study", "reproduction",
                                 "--sweep", "7"])
    assert result.exit_code == 2 and "no sweep 7" in result.output and not out.exists()


def test_where_and_unknown_studies_are_refused(stored, tmp_path):
    out = tmp_path / "out"
    result = runner.invoke(app, ["report", "--db", str(stored), "--out", str(out), "--study", "reproduction",
                                 "--where", "hosv=3"])
    assert result.exit_code == 2 and "--where does not apply to --study" in result.output
    result = runner.invoke(app, ["report", "--db", str(stored), "--out", str(out), "--study", "paper"])
    assert result.exit_code == 2 and "unknown study 'paper'" in result.output and not out.exists()
