"""``truss-des report`` on a small stored sweep: every file, the figure's anatomy, byte-identical
output from the same database, post-hoc convergence, and clear failures through the CLI."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from typer.testing import CliRunner

from truss_des.cli.main import app
from truss_des.report import FILES, figures, write_report
from truss_des.report.summary import first_convergence, load_selection, post_hoc_convergence, summarize
from truss_des.sweep import run_sweep
from truss_des.sweep.grid import build_spec

runner = CliRunner()


def small_sweep(db: Path, name: str = "report-test", grid: dict[str, list[Any]] | None = None) -> Path:
    """Methods a and e x 5 and 8 HOSVs x 2 seeds, converged at the first completed iteration, at most
    12 iterations: some runs converge and some never do, in a few seconds."""
    entries = grid or {"learning.method": ["a", "e"], "hosv": [5, 8]}
    spec = build_spec({"name": name, "seeds": 2,
                       "convergence": {"max_iterations": 12, "window": 1, "tolerance": 0.0}, "grid": entries})
    run_sweep(spec, str(db), executor="local")
    return db


@pytest.fixture(scope="module")
def stored(tmp_path_factory) -> Path:
    return small_sweep(tmp_path_factory.mktemp("report") / "small.db")


@pytest.fixture(scope="module")
def cli_result(stored, tmp_path_factory):
    out = tmp_path_factory.mktemp("out") / "paper"
    return runner.invoke(app, ["report", "--db", str(stored), "--out", str(out)]), out


@pytest.fixture(scope="module")
def report_dir(cli_result) -> Path:
    result, out = cli_result
    assert result.exit_code == 0, result.output
    return out


def test_report_writes_every_file(report_dir):
    assert sorted(p.name for p in report_dir.iterdir()) == sorted(FILES)
    for name in FILES:
        assert (report_dir / name).stat().st_size > 0, name


def test_summary_csv_has_one_row_per_method_and_team_size_with_the_stored_numbers(stored, report_dir):
    table = pd.read_csv(report_dir / "summary.csv")
    assert list(zip(table["method"], table["hosv"])) == [("a", 5), ("a", 8), ("e", 5), ("e", 8)]
    runs = load_selection(stored).runs
    for r in table.itertuples():
        group = runs[(runs["method"] == r.method) & (runs["hosv"] == r.hosv)]
        done = group[group["converged"].astype(bool)]
        assert r.runs == len(group) == 2 and r.converged == len(done)
        assert r.iterations_total == group["iterations"].sum()
        if len(done):
            assert r.iterations_mean == pytest.approx(done["convergence_iteration"].astype(float).mean())
            assert r.steps_mean == pytest.approx(done["learned_steps"].mean())
        assert r.deadlocks_a + r.deadlocks_b + r.deadlocks_c + r.deadlocks_other + r.step_caps == (
            r.iterations_total - r.completed_iterations)


def test_deadlock_subkinds_csv_splits_every_deadlock_of_each_kind(report_dir):
    """deadlock_subkinds.csv adds up to summary.csv's deadlocks by kind, each sub-kind under its own kind."""
    from truss_des.sim.records import SUBKIND_KIND, DeadlockSubkind

    table = pd.read_csv(report_dir / "summary.csv")
    subkinds = pd.read_csv(report_dir / "deadlock_subkinds.csv")
    assert list(subkinds.columns) == ["method", "hosv", "kind", "subkind", "deadlocks", "share", "runs"]
    assert all(SUBKIND_KIND[DeadlockSubkind(s)].value == k for k, s in zip(subkinds["kind"], subkinds["subkind"]))
    for r in table.itertuples():
        cell = subkinds[(subkinds["method"] == r.method) & (subkinds["hosv"] == r.hosv)]
        for kind in ("a", "b", "c", "other"):
            assert cell.loc[cell["kind"] == kind, "deadlocks"].sum() == getattr(r, f"deadlocks_{kind}")
        assert cell["share"].sum() == pytest.approx(1, abs=1e-3) or cell.empty
    assert "## Deadlocks by kind and sub-kind" in (report_dir / "summary.md").read_text()


def test_claims_md_gives_a_verdict_for_each_claim(report_dir):
    text = (report_dir / "claims.md").read_text()
    claims = pd.read_csv(report_dir / "claims.csv")
    assert list(claims["claim"]) == [1, 2, 3, 4]
    # the sweep ran (a) and (e) only: every claim is about a method it never ran (issue 16)
    assert list(claims["verdict"]) == ["not tested"] * 4
    assert claims["reason"].str.startswith("not tested: the runs include no run of").all()
    for verdict in claims["verdict"]:
        assert f"**{verdict}**" in text
    assert "sweep 1 'report-test'" in text


def test_the_same_database_gives_byte_identical_files(stored, report_dir, tmp_path):
    copy = tmp_path / "copy.db"
    shutil.copy(stored, copy)
    write_report(copy, tmp_path / "again")
    for name in FILES:
        assert (tmp_path / "again" / name).read_bytes() == (report_dir / name).read_bytes(), name


def test_no_absolute_path_of_the_machine_in_the_text_outputs(stored, report_dir):
    for name in ("summary.md", "claims.md", "sweep.json", "fig9.svg"):
        assert str(stored.parent) not in (report_dir / name).read_text(), name


def test_fig9_has_two_panels_with_the_papers_axes_a_legend_and_a_cross_where_nothing_converged(stored):
    selection = load_selection(stored)
    table = summarize(selection)
    fig = figures.fig9(table, selection.runs)
    steps, iterations = fig.axes
    assert steps.get_ylabel() == "steps after learning"
    assert iterations.get_ylabel() == "iterations until learning"
    assert steps.get_xlabel() == iterations.get_xlabel() == "number of HOSVs"
    assert steps.get_title().startswith("(i)") and iterations.get_title().startswith("(ii)")
    assert [t.get_text() for t in iterations.get_xticklabels()] == ["5", "8"]
    assert [t.get_text() for t in steps.get_legend().get_texts()] == ["(a)", "(e)"]
    assert figures.CROSS_LABEL in [t.get_text() for t in fig.legends[0].get_texts()]
    for ax in (steps, iterations):
        crosses = {line.get_gid() for line in ax.get_lines() if (line.get_gid() or "").startswith("cross-")}
        bars = {patch.get_gid() for patch in ax.patches if patch.get_gid()}
        expected_crosses = {f"cross-{r.method}-{r.hosv}" for r in table.itertuples() if r.converged == 0}
        expected_bars = {f"bar-{r.method}-{r.hosv}" for r in table.itertuples() if r.converged > 0}
        assert crosses == expected_crosses and bars == expected_bars
    assert expected_crosses and expected_bars  # the small sweep has both kinds of cell


def test_learning_curves_have_a_steps_row_and_a_deadlock_row_per_team_size(stored):
    selection = load_selection(stored)
    data = figures.curves(selection.runs, selection.iterations, window=3)
    fig = figures.learning_curves(data, window=3)
    assert len(fig.axes) == 4
    assert fig.axes[0].get_ylabel().startswith("steps") and fig.axes[2].get_ylabel().startswith("deadlock rate")
    assert [ax.get_title() for ax in fig.axes[:2]] == ["5 HOSVs", "8 HOSVs"]
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["(a)", "(e)"]
    assert data["deadlock_rate"].between(0, 1).all()


def test_post_hoc_convergence_with_the_stored_criterion_gives_the_stored_result(stored):
    selection = load_selection(stored)
    again = post_hoc_convergence(selection, window=1, tolerance=0.0).runs
    assert list(again["converged"]) == [bool(v) for v in selection.runs["converged"]]
    pd.testing.assert_series_equal(again["convergence_iteration"], selection.runs["convergence_iteration"],
                                   check_dtype=False)
    assert not again["censored"].any()


def test_post_hoc_convergence_marks_runs_that_stopped_before_a_stricter_criterion_could_decide(stored):
    runs = post_hoc_convergence(load_selection(stored), window=3, tolerance=0.0).runs
    stopped = runs["iterations"] < runs["max_iterations"]
    assert (runs.loc[stopped, "censored"] == ~runs.loc[stopped, "converged"]).all()
    assert not runs.loc[~stopped, "censored"].any()


def test_first_convergence_restarts_at_a_deadlock_and_allows_the_tolerance():
    outcomes = ["complete", "complete", "deadlock", "complete", "complete", "complete"]
    steps = [40, 40, 10, 40, 44, 41]
    assert first_convergence(outcomes, steps, 3, 0.1) == (6, pytest.approx(125 / 3))
    assert first_convergence(outcomes, steps, 3, 0.05) == (None, None)
    assert first_convergence(outcomes, steps, 2, 0.0) == (2, 40.0)


def test_cli_report_writes_the_files_and_prints_the_verdicts(cli_result):
    result, out = cli_result
    assert result.exit_code == 0, result.output
    assert "claim 1:" in result.output and "claim 4:" in result.output and (out / "fig9.svg").exists()


def test_cli_missing_database_exits_3_without_a_traceback(tmp_path):
    result = runner.invoke(app, ["report", "--db", str(tmp_path / "none.db"), "--out", str(tmp_path / "r")])
    assert result.exit_code == 3
    assert "no database" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "none.db").exists()


def test_cli_output_path_that_is_a_file_exits_2(stored, tmp_path):
    target = tmp_path / "taken"
    target.write_text("x")
    result = runner.invoke(app, ["report", "--db", str(stored), "--out", str(target)])
    assert result.exit_code == 2 and "is a file" in result.output


def test_cli_unwritable_output_directory_exits_2(stored, tmp_path):
    """An output directory that cannot be created gives exit 2 and a message, not a traceback.

    Root ignores permission bits, so as root the directory is a read-only tmpfs mount instead.
    """
    locked = tmp_path / "locked"
    locked.mkdir()
    as_root = os.geteuid() == 0
    if as_root:
        subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(locked)], check=True)
    else:
        locked.chmod(0o500)
    try:
        result = runner.invoke(app, ["report", "--db", str(stored), "--out", str(locked / "sub")])
    finally:
        if as_root:
            subprocess.run(["umount", str(locked)], check=True)
        else:
            locked.chmod(0o700)
    assert result.exit_code == 2 and "output directory" in result.output
    assert "Traceback" not in result.output


def test_a_database_with_several_sweeps_needs_sweep_and_mixed_configurations_need_where(stored, tmp_path):
    db = tmp_path / "two.db"
    shutil.copy(stored, db)
    small_sweep(db, "by-G", {"learning.method": ["e"], "hosv": [5], "learning.G": [0.25, 0.75]})
    result = runner.invoke(app, ["report", "--db", str(db), "--out", str(tmp_path / "r")])
    assert result.exit_code == 2 and "--sweep" in result.output and "'by-G'" in result.output
    result = runner.invoke(app, ["report", "--db", str(db), "--sweep", "2", "--out", str(tmp_path / "r")])
    assert result.exit_code == 2 and "learning.G" in result.output and "--where" in result.output
    chosen = load_selection(db, sweep_id=2, where={"learning.G": 0.25})
    assert summarize(chosen)["runs"].tolist() == [2] and chosen.base["learning.G"] == 0.25
    result = runner.invoke(app, ["report", "--db", str(db), "--sweep", "2", "--where", "learning.H=1",
                                 "--out", str(tmp_path / "r")])
    assert result.exit_code == 2 and "not a configuration field" in result.output
