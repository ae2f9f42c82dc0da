"""``truss-des report --study baselines``: a real tiny sweep of (c), (e), untrained play and Q-learning into
SQLite reported end to end; the optimum hook with and without a table ``optima``; the rules that decide who
wins; the preset; and clear errors."""

from __future__ import annotations

import json
import math
import shutil
import sqlite3
from datetime import datetime
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from test_report_output import small_sweep
from truss_des.cli.main import app
from truss_des.config import MODEL_REVISION
from truss_des.db import optima
from truss_des.report import baselines, figures
from truss_des.report.summary import ReportError
from truss_des.sweep import run_sweep
from truss_des.sweep.grid import build_spec, expand, load_preset

runner = CliRunner()
CASES = [{"learning.learner": ["profit-sharing"], "learning.method": ["c", "e"]},
         {"learning.learner": ["none"]}, {"learning.learner": ["q-learning"]}]


@pytest.fixture(scope="module")
def stored(tmp_path_factory) -> Path:
    """(c), (e), untrained play and Q-learning x 2 and 3 HOSVs x 2 seeds on one triangle, 25 iterations."""
    db = tmp_path_factory.mktemp("baselines") / "b.db"
    spec = build_spec({"name": "baselines-test", "seeds": 2, "truss": {"triangles": 1},
                       "convergence": {"max_iterations": 25}, "grid": {"hosv": [2, 3], "cases": CASES}})
    run_sweep(spec, str(db), executor="local")
    return db


def with_optima(source: Path, target: Path, rows: list[tuple]) -> Path:
    """A copy of ``source`` with rows (hosv, geometry, triangles, steps, bound_kind, lower_bound) in table
    ``optima``, stored the way ``truss-des optimum`` stores them."""
    shutil.copy(source, target)
    for number, (hosv, geometry, triangles, steps, kind, lower) in enumerate(rows):
        optima.save(target, {"hosv": hosv, "geometry": geometry, "triangles": triangles, "config_fingerprint": f"f{number}",
                             "steps": steps, "bound_kind": kind, "lower_bound": lower, "schedule": "[]",
                             "created_at": datetime(2026, 1, 1), "config": {}, "time_limit": 1.0, "solve_seconds": 0.1,
                             "expanded": 1, "model_revision": MODEL_REVISION, "package_version": "test"})
    return target


def test_the_study_labels_every_run_and_writes_every_file(stored, tmp_path):
    result = baselines.write_baselines(stored, tmp_path / "out")
    assert sorted(p.name for p in result.files) == sorted([*baselines.FILES, "baselines-test.toml"])
    runs = result.data.runs
    assert runs.groupby("method").size().to_dict() == {"c": 4, "e": 4, "untrained": 4, "q-learning": 4}
    summary = result.summary
    assert list(zip(summary["method"], summary["hosv"])) == [
        (m, h) for m in ("c", "e", "untrained", "q-learning") for h in (2, 3)]
    stored_runs = sqlite3.connect(stored).execute(
        "SELECT json_extract(config, '$.learning.learner'), hosv, SUM(converged), SUM(completed_iterations),"
        " SUM(iterations) FROM runs GROUP BY 1, 2 ORDER BY 1, 2").fetchall()
    by = {(learner, hosv): (conv, done, total) for learner, hosv, conv, done, total in stored_runs}
    for learner, label in (("none", "untrained"), ("q-learning", "q-learning")):
        for hosv in (2, 3):
            row = summary[(summary["method"] == label) & (summary["hosv"] == hosv)].iloc[0]
            conv, done, total = by[(learner, hosv)]
            assert (row["converged"], row["completed_iterations"], row["iterations_total"]) == (conv, done, total)
    assert len(result.comparison) == 2 * 2 * 2  # methods x baselines x team sizes
    readme = (tmp_path / "out" / "README.md").read_text()
    assert f"model revision {MODEL_REVISION}" in readme and "## Verdict" in readme
    assert "Against untrained play" in readme and "Against Q-learning" in readme
    assert "truss-des report --db baselines.db --out results/out --study baselines" in readme


def test_without_a_stored_optimum_the_report_says_how_to_compute_it(stored, tmp_path):
    result = baselines.write_baselines(stored, tmp_path / "out")
    assert result.data.optimum is None
    assert "optimum not computed: run `truss-des optimum" in (tmp_path / "out" / "README.md").read_text()
    assert result.summary["steps_ratio_max"].isna().all()
    svg = (tmp_path / "out" / "fig9.svg").read_text()
    assert "optimum-" not in svg
    assert "bar-q-learning-" in svg or "cross-q-learning-" in svg


def test_a_stored_optimum_is_drawn_on_panel_i_and_divides_the_steps(stored, tmp_path):
    """hosv 2: exact 4; hosv 3: a schedule of 6 steps with a proven lower bound 5; rows of a chain truss and of
    a larger warren truss are another world and ignored."""
    db = with_optima(stored, tmp_path / "o.db", [(2, "warren", 1, 4, "exact", 4), (3, "warren", 1, 6, "upper", 5),
                                                 (3, "chain", 1, 1, "exact", 1), (2, "warren", 6, 3, "exact", 3)])
    result = baselines.write_baselines(db, tmp_path / "out")
    optimum = result.data.optimum
    assert optimum.to_dict("records") == [{"hosv": 2, "lower": 4.0, "upper": 4.0, "exact": True, "time_limit": 1.0},
                                          {"hosv": 3, "lower": 5.0, "upper": 6.0, "exact": False, "time_limit": 1.0}]
    summary = result.summary
    for row in summary.itertuples(index=False):
        if pd.isna(row.steps_mean):
            continue
        assert row.steps_ratio_max == pytest.approx(row.steps_mean / (4.0 if row.hosv == 2 else 5.0))
        assert row.steps_ratio_min == pytest.approx(row.steps_mean / (4.0 if row.hosv == 2 else 6.0))
    svg = (tmp_path / "out" / "fig9.svg").read_text()
    assert all(gid in svg for gid in ("optimum-exact-2", "optimum-lower-3", "optimum-upper-3"))
    readme = (tmp_path / "out" / "README.md").read_text()
    assert "optimum not computed" not in readme and "exact for 2 HOSVs, bounds for 3" in readme
    assert "truss-des optimum --hosv 2 --geometry warren --time-limit 1 --db baselines.db" in readme
    assert "truss-des optimum --hosv 3 --geometry warren --time-limit 1 --db baselines.db" in readme


def test_optimum_bounds_combine_the_rows_of_a_team_size():
    """exact gives both bounds; upper gives its steps (and its lower_bound, if any); lower gives lower_bound, or
    its steps when that is unset; per team size the best of each."""
    rows = pd.DataFrame([(5, "warren", 30, "exact", 30), (6, "warren", 28, "upper", None), (6, "warren", 27, "upper", 25),
                         (7, "warren", 20, "lower", None), (8, "warren", 40, "lower", 22)],
                        columns=list(baselines.OPTIMA_COLUMNS))
    got = baselines.optimum_bounds(rows).set_index("hosv")
    assert (got.loc[5, "lower"], got.loc[5, "upper"], got.loc[5, "exact"]) == (30.0, 30.0, True)
    assert (got.loc[6, "lower"], got.loc[6, "upper"], got.loc[6, "exact"]) == (25.0, 27.0, False)
    assert got.loc[7, "lower"] == 20.0 and math.isnan(got.loc[7, "upper"]) and not got.loc[7, "exact"]
    assert got.loc[8, "lower"] == 22.0 and math.isnan(got.loc[8, "upper"])


def cell(converged: int, steps: float, completion: float) -> pd.Series:
    return pd.Series({"converged": converged, "steps_mean": steps, "completion_rate": completion})


def test_who_wins_converged_runs_then_steps_then_completion():
    assert baselines._wins(cell(3, 40.0, 0.5), cell(2, 30.0, 0.9)) == ("method", "converged runs")
    assert baselines._wins(cell(2, 40.0, 0.5), cell(2, 30.0, 0.1)) == ("baseline", "steps after learning")
    assert baselines._wins(cell(0, math.nan, 0.5), cell(0, math.nan, 0.4)) == ("method", "completion rate")
    assert baselines._wins(cell(0, math.nan, 0.4), cell(0, math.nan, 0.4)) == ("tie", "equal")


def test_a_sweep_without_baselines_is_refused_with_what_to_do(tmp_path):
    db = small_sweep(tmp_path / "paper.db")
    with pytest.raises(ReportError, match="no untrained or Q-learning runs.*--preset baselines"):
        baselines.load_baselines(db)
    result = runner.invoke(app, ["report", "--db", str(db), "--out", str(tmp_path / "x"), "--study", "baselines"])
    assert result.exit_code == 2 and "no untrained or Q-learning runs" in result.output
    assert not (tmp_path / "x").exists()


def test_the_cli_writes_the_study_and_refuses_options_that_do_not_apply(stored, tmp_path):
    out = tmp_path / "cli"
    result = runner.invoke(app, ["report", "--db", str(stored), "--out", str(out), "--study", "baselines"],
                           env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "16 runs" in result.output and "Against Q-learning" in result.output
    refused = runner.invoke(app, ["report", "--db", str(stored), "--out", str(tmp_path / "y"), "--study", "baselines",
                                  "--window", "3"])
    assert refused.exit_code == 2 and "do not apply to --study baselines" in refused.output
    unknown = runner.invoke(app, ["report", "--db", str(stored), "--out", str(tmp_path / "z"), "--study", "nope"])
    assert unknown.exit_code == 2 and "baselines" in unknown.output
    scripted = runner.invoke(app, ["report", "--db", str(stored), "--out", str(tmp_path / "j"), "--study", "baselines",
                                   "--format", "json"])
    assert scripted.exit_code == 0, scripted.output
    data = json.loads(scripted.stdout)
    assert data["runs"] == 16 and "README.md" in data["files"] and data["verdict"][0].startswith("Against untrained")
    assert [(r["method"], r["hosv"]) for r in data["summary"]] == [
        (m, h) for m in ("c", "e", "untrained", "q-learning") for h in (2, 3)]


def test_a_paper_figure_draws_exactly_the_methods_legend_as_before(stored):
    """Only (a)-(e) in the table: no baseline bar, the legend title of the paper's figure."""
    data = baselines.load_baselines(stored)
    table = baselines.summary_frame(data)
    fig = figures.fig9(table[table["method"].isin(["c", "e"])])
    legend = fig.axes[0].get_legend()
    assert legend.get_title().get_text() == "method (Fig. 3)"
    assert [t.get_text() for t in legend.get_texts()] == ["(c)", "(e)"]
    full = figures.fig9(table).axes[0].get_legend()
    assert [t.get_text() for t in full.get_texts()] == ["(c)", "(e)", "untrained play", "Q-learning"]


def test_the_baselines_preset_is_the_paper_world_with_two_baselines():
    spec = build_spec(load_preset("baselines"))
    runs = list(expand(spec))
    assert len(runs) == 7 * 6 * 5
    learners = {(r.config.learning.learner, r.config.learning.method if r.config.learning.learner == "profit-sharing"
                 else None) for r in runs}
    assert learners == {("profit-sharing", m) for m in "abcde"} | {("none", None), ("q-learning", None)}
    paper = {r.key for r in expand(build_spec(load_preset("paper")))}
    assert paper <= {r.key for r in runs}  # (a)-(e) are the paper preset's runs, same keys and seeds
    assert spec.trace == "iterations"
