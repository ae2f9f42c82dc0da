"""``truss-des sweep`` through typer's CliRunner: what users type, what they see, what is (not) written."""

from __future__ import annotations

import hashlib

import pytest
from sweep_support import stored_runs
from typer.testing import CliRunner

from truss_des.cli.main import app

runner = CliRunner()
TINY = ["--set", "convergence.max_iterations=5", "--executor", "local", "--quiet"]


def invoke(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_methods_team_sizes_and_seeds_from_flags_run_the_product(tmp_path):
    db = tmp_path / "flags.db"
    result = invoke("sweep", "--methods", "c,e", "--hosv", "3-4", "--seeds", "2", "--db", str(db), *TINY)
    assert result.exit_code == 0, result.output
    assert "8 runs computed, 0 reused" in result.output
    runs = stored_runs(db)
    assert len(runs) == 8 and {(r["method"], r["hosv"]) for r in runs.values()} == {
        (m, h) for m in "ce" for h in (3, 4)}


def test_running_the_same_command_again_reports_every_run_reused(tmp_path):
    db = str(tmp_path / "again.db")
    args = ("sweep", "--methods", "e", "--hosv", "3", "--seeds", "2", "--db", db, *TINY)
    assert invoke(*args).exit_code == 0
    result = invoke(*args)
    assert result.exit_code == 0 and "0 runs computed, 2 reused" in result.output


def test_no_grid_at_all_runs_the_smoke_preset_into_the_default_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = invoke("sweep", "--executor", "local", "--quiet")
    assert result.exit_code == 0, result.output
    assert len(stored_runs(tmp_path / "truss-des.db")) == 8


def test_a_sweep_file_with_a_grid_table(tmp_path):
    config = tmp_path / "sweep.toml"
    config.write_text('name = "g"\nseeds = 1\n[convergence]\nmax_iterations = 4\n'
                      '[grid]\n"learning.G" = [0.25, 0.75]\nhosv = [3]\n')
    db = tmp_path / "file.db"
    result = invoke("sweep", "--config", str(config), "--db", str(db), "--executor", "local", "--quiet")
    assert result.exit_code == 0, result.output
    assert sorted(r["g"] for r in stored_runs(db).values()) == [0.25, 0.75]


def test_dry_run_lists_the_runs_and_which_are_stored_and_writes_nothing(tmp_path):
    db = tmp_path / "dry.db"
    args = ("sweep", "--methods", "e", "--hosv", "3,4", "--db", str(db), "--set", "convergence.max_iterations=5")
    result = invoke(*args, "--dry-run")
    assert result.exit_code == 0 and "2 to compute" in result.output and not db.exists()
    assert invoke(*args, "--hosv", "3", *TINY).exit_code == 0  # the last --hosv wins
    before = digest(db)
    result = invoke(*args, "--dry-run")
    assert "1 stored, 1 to compute" in result.output.replace("\n", " ")
    assert digest(db) == before


def test_the_paper_preset_dry_run_has_150_runs(tmp_path):
    result = invoke("sweep", "--preset", "paper", "--db", str(tmp_path / "p.db"), "--dry-run")
    assert result.exit_code == 0 and "150 runs" in result.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--grid", "hosv="], "hosv is an empty list"),
        (["--grid", "learning.colour=1,2"], "unknown parameter 'learning.colour'"),
        (["--grid", "speed=1,2"], "unknown parameter 'speed'"),
        (["--methods", "a,x"], "learning.method"),
        (["--hosv", "0-2"], "hosv"),
        (["--workers", "0"], "--workers"),
        (["--workers", "-3"], "--workers"),
        (["--seeds", "0"], "seeds"),
        (["--preset", "huge"], "unknown preset 'huge'"),
        (["--preset", "smoke", "--config", "x.toml"], "either --config or --preset"),
        (["--executor", "threads"], "--executor"),
        (["--executor", "dask"], "--scheduler"),
        (["--config", "missing.toml"], "not found"),
    ],
)
def test_bad_sweeps_fail_with_a_clear_message_and_exit_2_before_anything_is_written(tmp_path, args, message):
    db = tmp_path / "bad.db"
    result = runner.invoke(app, ["sweep", "--db", str(db), *args])
    assert result.exit_code == 2, result.output
    assert message in result.output.replace("\n", " ")
    assert "Traceback" not in result.output
    assert not db.exists()


def test_a_bad_grid_leaves_an_existing_database_unchanged(tmp_path):
    db = tmp_path / "kept.db"
    assert invoke("sweep", "--methods", "e", "--hosv", "3", "--db", str(db), *TINY).exit_code == 0
    before = digest(db)
    for args in (["--grid", "hosv="], ["--methods", "q"], ["--grid", "nope=1"], ["--workers", "0"]):
        assert runner.invoke(app, ["sweep", "--db", str(db), *args]).exit_code == 2
    assert digest(db) == before


def test_a_database_that_is_not_sqlite_exits_3(tmp_path):
    bad = tmp_path / "text.db"
    bad.write_text("not a database")
    result = runner.invoke(app, ["sweep", "--db", str(bad), *TINY])
    assert result.exit_code == 3 and "not a SQLite database" in result.output
    assert bad.read_text() == "not a database"
