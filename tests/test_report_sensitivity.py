"""The sensitivity study: restricting to the common grid, re-deciding convergence exactly (censored
runs replayed), and the verdict table and heat map over alternatives."""

from __future__ import annotations

import pandas as pd
import pytest

from test_report_output import small_sweep
from truss_des.report import sensitivity
from truss_des.report.summary import load_selection, post_hoc_convergence
from truss_des.sweep.seeds import replicate_seed


@pytest.fixture(scope="module")
def dbs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dbs")
    small_sweep(folder / "paper.db")
    return folder


def test_restrict_keeps_the_team_sizes_and_the_first_replicates(dbs):
    chosen = sensitivity.restrict(load_selection(dbs / "paper.db"), hosv=(8,), replicates=1)
    assert set(chosen.runs["hosv"]) == {8} and set(chosen.runs["seed"]) == {replicate_seed(0, 0)}
    assert set(chosen.iterations["run_id"]) == set(chosen.runs["id"])


def test_censored_runs_are_replayed_and_decided_under_the_new_criterion(dbs):
    selection = post_hoc_convergence(load_selection(dbs / "paper.db"), window=2, tolerance=1.0)
    censored = int(selection.runs["censored"].sum())
    assert censored > 0  # runs that stopped at the stored window-1 criterion
    resolved, replayed = sensitivity.resolve_censored(selection, window=2, tolerance=1.0)
    assert replayed == censored and not resolved.runs["censored"].any()
    again = resolved.runs[selection.runs["censored"].astype(bool)]
    assert (again["converged"].astype(bool) | (again["iterations"] == again["max_iterations"])).all()


def test_run_writes_the_table_the_heat_map_and_each_alternatives_claims(dbs, tmp_path):
    alternatives = (sensitivity.Alternative("default_full", "defaults", "paper.db"),
                    sensitivity.Alternative("tolerant", "window 2, 100 %", "paper.db", window=2, tolerance=1.0))
    frame = sensitivity.run(dbs, tmp_path, alternatives)
    assert list(frame["alternative"]) == ["default_full", "tolerant"]
    table = pd.read_csv(tmp_path / "sensitivity.csv")
    # the sweep ran (a) and (e) only: every claim is about a method it lacks ((b); (c), (d)), so none is tested
    assert set(table[["claim1", "claim2", "claim3", "claim4"]].stack()) == {sensitivity.claim_checks.NOT_TESTED}
    for name in ("sensitivity.md", "sensitivity.png", "sensitivity.svg", "default_full/claims.md",
                 "tolerant/summary.csv"):
        assert (tmp_path / name).exists(), name
    fig = sensitivity.heatmap(frame)
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()] == ["default_full (8 runs)", "tolerant (8 runs)"]


def test_a_missing_database_is_exit_3(tmp_path, capsys):
    assert sensitivity.main(["--dbs", str(tmp_path), "--out", str(tmp_path / "o"), "--only", "G_0.25"]) == 3
    assert "no database" in capsys.readouterr().err
