"""`truss-des report --study failsafe` on the failsafe-smoke sweep: the files, and numbers that match the rows."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from typer.testing import CliRunner

from truss_des.cli.main import app
from truss_des.db import loaders
from truss_des.report.failsafe import balanced, verdict


def cli(*args: str):
    return CliRunner().invoke(app, list(args), env={"COLUMNS": "200"})


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    folder = tmp_path_factory.mktemp("failsafe")
    db = folder / "fs.db"
    result = cli("sweep", "--preset", "failsafe-smoke", "--db", str(db), "--workers", "1", "--quiet")
    assert result.exit_code == 0, result.output
    out = folder / "out"
    result = cli("report", "--db", str(db), "--out", str(out), "--study", "failsafe")
    assert result.exit_code == 0, result.output
    return db, out, result.output


def test_the_study_writes_its_files_and_a_verdict(study):
    _db, out, output = study
    names = {p.name for p in out.iterdir()}
    assert names == {"runs.csv", "summary.csv", "summary.md", "by_hosv.csv", "recovery.png", "recovery.svg",
                     "README.md"}
    assert "the paper's fail-safe claim" in output
    readme = (out / "README.md").read_text()
    assert "not tested" in readme  # the smoke sweep has (c) and (e) only: no (a), (b) to compare with
    assert "truss-des report --db failsafe.db --out" in readme and "model revision 3" in readme


def test_format_json_gives_the_verdict_and_summary_to_a_script(study, tmp_path):
    db, out, _output = study
    result = cli("report", "--db", str(db), "--out", str(tmp_path / "j"), "--study", "failsafe", "--format", "json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    written = pd.read_csv(out / "summary.csv")
    assert data["verdict"] == "not tested" and data["runs"] == len(pd.read_csv(out / "runs.csv"))
    assert [(r["method"], r["mode"]) for r in data["summary"]] == list(zip(written["method"], written["mode"]))


def test_each_run_row_matches_its_stored_iterations(study):
    db, out, _ = study
    rows = pd.read_csv(out / "runs.csv")
    assert len(rows) == 4 and set(rows["mode"]) == {"stop", "slow"}
    iterations = loaders.load_iterations(db)
    for row in rows.itertuples():
        its = iterations[iterations["run_id"] == row.run_id]
        before = its[(its["number"] >= row.fault_iteration - 50) & (its["number"] < row.fault_iteration)]
        assert row.completed_before_pct == pytest.approx(100 * (before["outcome"] == "complete").mean())
    runs = loaders.load_runs(db)
    impossible = set(runs.loc[runs["impossible_at"].notna(), "id"])
    assert set(rows.loc[rows["impossible"], "run_id"]) == impossible
    assert not rows.loc[rows["impossible"], "recovered"].any()  # an impossible run never recovers


def test_the_summary_counts_the_runs_per_method_and_mode(study):
    _db, out, _ = study
    summary = pd.read_csv(out / "summary.csv")
    assert sorted(zip(summary["method"], summary["mode"])) == [("c", "slow"), ("c", "stop"), ("e", "slow"),
                                                                ("e", "stop")]
    assert set(summary["runs"]) == {1}


def test_balanced_keeps_only_seeds_finished_in_every_cell():
    rows = pd.DataFrame({"method": ["c", "c", "e"], "mode": ["stop"] * 3, "hosv": [5] * 3, "seed": [1, 2, 1]})
    kept, left_out = balanced(rows)
    assert list(kept["seed"]) == [1, 1] and left_out == 1


def test_the_verdict_compares_c_to_e_with_a_and_b_per_mode():
    def rows(method, recovered, after):
        return {"method": method, "mode": "leave", "recovered": recovered, "completed_after_pct": after,
                "completed_before_pct": 50.0,
                "impossible": False}

    frame = pd.DataFrame([rows("c", True, 80), rows("e", True, 70), rows("a", False, 20), rows("b", False, 30)])
    word, lines = verdict(frame)
    assert word == "supported" and "holds" in lines[0]
    frame.loc[frame["method"].isin(["a", "b"]), ["recovered", "completed_after_pct"]] = [True, 95]
    word, _ = verdict(frame)
    assert word == "not supported"
