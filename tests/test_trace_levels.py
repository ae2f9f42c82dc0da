"""Trace levels (issue 13): ``--trace full | iterations | outcomes`` on run and sweep, ``trace`` in sweep files.

Each level is checked on real databases (SQLite files, and the PostgreSQL server of the suite) row for
row against the same run stored in full: ``full`` is what a store without the option writes, ``iterations``
is that minus the fired rules, ``outcomes`` minus the deadlocks and their waits too. Sweeps carry the level
to process-pool and Dask workers and through the merge of run files; the level is in neither the sweep's
identity nor any run's key, so a sweep resumes across levels. ``audit`` says what a lower level did not
store; ``report`` and ``report --study`` work from runs and iterations alone.
"""

from __future__ import annotations

import json
import shlex
import sqlite3
from pathlib import Path

import pytest
from db_support import VOLATILE, backend_url, dump, pg_schema_url, pg_url, small_config  # noqa: F401 - pg_url is a fixture
from sqlalchemy import create_engine, inspect, text
from sweep_support import _plain, stored_runs, stored_trace, tiny_spec
from typer.testing import CliRunner

from truss_des.cli.main import app
from truss_des.config import ConfigError, load_config
from truss_des.db.models import Run
from truss_des.db.store import open_store
from truss_des.db.writer import NO_FIRED, TraceWriter
from truss_des.runner import execute
from truss_des.sim.learner import LearningRun
from truss_des.sweep import run_sweep
from truss_des.sweep.grid import build_spec
from truss_des.vocabulary import TRACE_LEVELS

# the view fired_rules and the tables under it (revision 0007)
FIRED = ("fired_rules", "fired_compact", "fired_rules_wide", "strength_values", "delta_values")
DROPPED = {"full": (), "iterations": FIRED, "outcomes": (*FIRED, "deadlocks", "deadlock_waits")}


def _cli(*args: str):
    return CliRunner().invoke(app, list(args), env={"COLUMNS": "200"})


def _store(url: str, trace: str | None = None, background: bool = False) -> int:
    options = {} if trace is None else {"trace": trace}
    with open_store(url, background=background, **options) as store:
        return execute(small_config(), store).run_id


def _without_level(rows: dict[str, list[tuple]]) -> dict[str, list[tuple]]:
    """A dump with runs.trace_level blanked: the one column that says which level a run was stored at."""
    kept = [c.name for c in Run.__table__.c if c.name not in VOLATILE["runs"]]  # the dump's runs columns
    at = kept.index("trace_level")
    return {**rows, "runs": [row[:at] + (None,) + row[at + 1:] for row in rows["runs"]]}


def _level_of(url: str) -> list[str | None]:
    engine = create_engine(url)
    try:
        with engine.connect() as connection:
            return list(connection.execute(text("SELECT trace_level FROM runs ORDER BY id")).scalars())
    finally:
        engine.dispose()


# -- what each level stores ------------------------------------------------------------------------

@pytest.mark.parametrize("background", [False, True], ids=["in-process", "background-writer"])
def test_each_level_stores_exactly_its_rows_in_a_sqlite_file(tmp_path, background):
    urls = {level: f"sqlite:///{tmp_path / f'{level}.db'}" for level in TRACE_LEVELS}
    plain = f"sqlite:///{tmp_path / 'plain.db'}"
    _store(plain, background=background)  # no option at all: today's behaviour
    for level, url in urls.items():
        _store(url, level, background=background)
    reference = dump(plain)
    assert dump(urls["full"]) == reference  # `full` is byte for byte what a store without the option writes
    assert _level_of(plain) == ["full"] and _level_of(urls["full"]) == ["full"]
    assert reference["fired_rules"] and reference["deadlocks"] and reference["deadlock_waits"] and reference["rules"]
    for level in ("iterations", "outcomes"):
        got = dump(urls[level])
        assert _level_of(urls[level]) == [level]
        expected = {table: ([] if table in DROPPED[level] else rows) for table, rows in reference.items()}
        assert _without_level(got) == _without_level(expected), level
    # the sub-kind survives at every level, on the iteration row; at full it equals the deadlock's own
    with sqlite3.connect(tmp_path / "full.db") as connection:
        pairs = connection.execute("SELECT i.deadlock_subkind, d.subkind FROM iterations i JOIN deadlocks d "
                                   "ON d.run_id = i.run_id AND d.iteration = i.number").fetchall()
        counted = connection.execute("SELECT count(*) FROM iterations WHERE deadlock_kind IS NOT NULL").fetchone()[0]
    assert pairs and len(pairs) == counted and all(a == b and a is not None for a, b in pairs)
    with sqlite3.connect(tmp_path / "outcomes.db") as connection:
        subkinds = connection.execute("SELECT count(deadlock_subkind) FROM iterations").fetchone()[0]
    assert subkinds == counted


def test_each_level_on_postgresql(pg_url):
    url = pg_url.render_as_string(hide_password=False)
    for level in TRACE_LEVELS:
        _store(url, level)
    engine = create_engine(pg_url)
    try:
        with engine.connect() as connection:
            runs = dict(connection.execute(text("SELECT id, trace_level FROM runs")).all())
            counts = {table: dict(connection.execute(text(f"SELECT run_id, count(*) FROM {table} GROUP BY run_id")).all())
                      for table in ("iterations", "fired_rules", "deadlocks", "deadlock_waits", "rules")}
            summary = dict(connection.execute(text("SELECT run_id, trace_level FROM run_summary")).all())
    finally:
        engine.dispose()
    assert sorted(runs.values()) == sorted(TRACE_LEVELS) and summary == runs
    by_level = {level: run_id for run_id, level in runs.items()}
    full = by_level["full"]
    for level, run_id in by_level.items():
        for table, per_run in counts.items():
            expected = 0 if table in DROPPED[level] else per_run[full]
            assert per_run.get(run_id, 0) == expected, (level, table)


def test_a_lower_level_builds_no_rows_it_does_not_write():
    """The writer's entries (what a background writer is sent) hold nothing a level leaves out."""
    records = list(LearningRun(small_config()))
    deadlocked = next(r for r in records if r.deadlock is not None)
    for level in TRACE_LEVELS:
        writer = TraceWriter(trace=level)
        writer.add(1, deadlocked)
        ((row, columns, heads, waits),) = writer.entries()
        assert row[-1] == deadlocked.deadlock.subkind.value  # deadlock_subkind, at every level
        assert (columns is deadlocked.trace) if level == "full" else (columns is NO_FIRED)
        assert bool(heads) == bool(waits) == (level != "outcomes")
    with pytest.raises(ConfigError, match="allowed: full, iterations, outcomes"):
        TraceWriter(trace="none")


def test_a_bad_level_is_refused_before_anything_is_written(tmp_path):
    db = tmp_path / "x.db"
    result = _cli("run", "--trace", "everything", "--db", str(db), "-q")
    assert result.exit_code == 2 and "--trace: unknown trace level 'everything'" in result.output
    assert "allowed: full, iterations, outcomes" in result.output and not db.exists()
    result = _cli("sweep", "--methods", "e", "--hosv", "3", "--trace", "fired", "--db", str(db), "-q")
    assert result.exit_code == 2 and "--trace: unknown trace level 'fired'" in result.output and not db.exists()
    sweep_file = tmp_path / "sweep.toml"
    sweep_file.write_text('trace = "compact"\n[grid]\nhosv = [3]\n')
    result = _cli("sweep", "--config", str(sweep_file), "--db", str(db), "-q")
    assert result.exit_code == 2 and "trace: unknown trace level 'compact'" in result.output and not db.exists()
    with pytest.raises(ConfigError, match="trace: unknown trace level 3"):
        build_spec({"trace": 3, "grid": {"hosv": [3]}})
    with pytest.raises(ConfigError, match="unknown trace level"):
        open_store(str(db), trace="FULL")
    assert not db.exists()


def test_the_level_is_not_the_sweeps_identity_nor_any_runs_key():
    grid = {"hosv": [3, 4]}
    plain = build_spec({"grid": grid, "convergence": {"max_iterations": 3}})
    levels = {level: build_spec({"trace": level, "grid": grid, "convergence": {"max_iterations": 3}})
              for level in TRACE_LEVELS}
    assert plain.trace == "full" and levels["outcomes"].trace == "outcomes"
    from truss_des.sweep.grid import expand

    for spec in levels.values():
        assert spec.to_dict() == plain.to_dict()
        assert [(r.key, r.config.fingerprint()) for r in expand(spec)] == [
            (r.key, r.config.fingerprint()) for r in expand(plain)]
    # --trace wins over the file's key
    assert build_spec({"trace": "outcomes", "grid": grid}, trace="iterations").trace == "iterations"


def test_the_presets_levels():
    from truss_des.sweep.grid import load_preset

    assert build_spec(load_preset("reproduction")).trace == "outcomes"
    for name in ("reproduction-smoke", "paper", "smoke"):
        assert build_spec(load_preset(name)).trace == "full"


# -- sweeps: workers, merge, resume -----------------------------------------------------------------

def _assert_level_sweep_equals_full(full_db, level_db, level: str) -> None:
    full_runs, level_runs = stored_runs(full_db), stored_runs(level_db)
    assert full_runs.keys() == level_runs.keys() and len(full_runs) == 8
    for key in full_runs:
        assert level_runs[key]["trace_level"] == level and full_runs[key]["trace_level"] == "full"
        plain = [{k: _plain(v) for k, v in runs[key].items() if k != "trace_level"} for runs in (level_runs, full_runs)]
        assert plain[0] == plain[1], key
    for table in ("iterations", "rules", "fired_rules", "deadlocks", "deadlock_waits"):
        full_rows, level_rows = stored_trace(full_db, table), stored_trace(level_db, table)
        assert full_rows, table
        assert level_rows == ([] if table in DROPPED[level] else full_rows), table


def test_a_process_pool_sweep_at_outcomes_stores_the_full_sweeps_runs_and_iterations(tmp_path):
    full_db, outcomes_db = tmp_path / "full.db", tmp_path / "outcomes.db"
    run_sweep(tiny_spec(), str(full_db), workers=2)
    spec = build_spec({"name": "tiny", "seeds": 2, "trace": "outcomes", "convergence": {"max_iterations": 8},
                       "grid": {"learning.method": ["c", "e"], "hosv": [3, 4]}})
    report = run_sweep(spec, str(outcomes_db), workers=2)
    assert report.executor == "process" and report.workers == 2 and len(report.computed) == 8
    _assert_level_sweep_equals_full(full_db, outcomes_db, "outcomes")


def test_the_records_and_local_paths_store_at_the_sweeps_level(tmp_path):
    full_db = tmp_path / "full.db"
    run_sweep(tiny_spec(), str(full_db), executor="local")
    spec = build_spec({"name": "tiny", "seeds": 2, "convergence": {"max_iterations": 8},
                       "grid": {"learning.method": ["c", "e"], "hosv": [3, 4]}}, trace="iterations")
    local_db, records_db = tmp_path / "local.db", tmp_path / "records.db"
    run_sweep(spec, str(local_db), executor="local")
    run_sweep(spec, str(records_db), workers=2, transport="records")
    _assert_level_sweep_equals_full(full_db, local_db, "iterations")
    _assert_level_sweep_equals_full(full_db, records_db, "iterations")


def test_a_process_pool_into_postgresql_writes_at_the_level(tmp_path, request):
    schemas = pg_schema_url()
    url = next(schemas).render_as_string(hide_password=False)
    request.addfinalizer(lambda: next(schemas, None))
    full_db = tmp_path / "full.db"
    run_sweep(tiny_spec(), str(full_db), executor="local")
    spec = build_spec({"name": "tiny", "seeds": 2, "trace": "outcomes", "convergence": {"max_iterations": 8},
                       "grid": {"learning.method": ["c", "e"], "hosv": [3, 4]}})
    report = run_sweep(spec, url, workers=2)
    assert all(o.run_id for o in report.computed)  # the workers wrote their runs themselves ('direct')
    _assert_level_sweep_equals_full(full_db, url, "outcomes")


def test_resuming_a_sweep_started_at_another_level_resumes_it(tmp_path):
    db = tmp_path / "s.db"
    first = run_sweep(tiny_spec(), str(db), executor="local")
    with sqlite3.connect(db) as connection:  # two runs did not finish (as after a kill -9)
        connection.execute("PRAGMA foreign_keys = ON")
        gone = [key for (key,) in connection.execute("SELECT run_key FROM runs ORDER BY id LIMIT 2")]
        connection.execute("UPDATE runs SET status = 'running' WHERE run_key IN (?, ?)", gone)
    spec = build_spec({"name": "tiny", "seeds": 2, "convergence": {"max_iterations": 8},
                       "grid": {"learning.method": ["c", "e"], "hosv": [3, 4]}}, trace="outcomes")
    again = run_sweep(spec, str(db), executor="local")
    assert again.sweep_id == first.sweep_id and len(again.plan.reused) == 6
    assert sorted(o.key for o in again.computed) == sorted(gone)
    runs = stored_runs(db)
    assert {k: r["trace_level"] for k, r in runs.items()} == {k: ("outcomes" if k in gone else "full") for k in runs}
    with sqlite3.connect(db) as connection:
        assert connection.execute("SELECT count(*) FROM sweeps").fetchone()[0] == 1


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as local:
        yield local


def test_a_dask_sweep_carries_the_level_to_its_workers(tmp_path, cluster):
    full_db, dask_db = tmp_path / "full.db", tmp_path / "dask.db"
    run_sweep(tiny_spec(), str(full_db), executor="local")
    spec = build_spec({"name": "tiny", "seeds": 2, "trace": "iterations", "convergence": {"max_iterations": 8},
                       "grid": {"learning.method": ["c", "e"], "hosv": [3, 4]}})
    report = run_sweep(spec, str(dask_db), executor="dask", scheduler=cluster.scheduler_address)
    assert report.executor == "dask" and len(report.computed) == 8
    _assert_level_sweep_equals_full(full_db, dask_db, "iterations")


# -- the migration ------------------------------------------------------------------------------------

@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_migration_0005_goes_down_to_0004_and_up_again(tmp_path, request, backend):
    """0005 adds runs.trace_level and iterations.deadlock_subkind, and run_summary shows the level; its
    downgrade restores 0004's tables and views with the rows kept; upgrading again gives NULL in both
    columns (a run stored before 0005 was stored in full, which run_summary says)."""
    from alembic import command

    from truss_des.db import migrate

    url = backend_url(backend, tmp_path, request)
    with open_store(url, trace="outcomes") as store:
        execute(small_config(), store)
    engine = create_engine(url)
    try:
        with engine.connect() as connection:
            assert migrate.current(connection) == migrate.head()
            assert connection.execute(text("SELECT trace_level FROM run_summary")).scalar_one() == "outcomes"
            subkinds = connection.execute(text("SELECT count(deadlock_subkind) FROM iterations")).scalar_one()
            assert subkinds > 0
            command.downgrade(migrate.alembic_config(connection), "0004")
            connection.commit()
            assert migrate.current(connection) == "0004"
            assert "trace_level" not in {c["name"] for c in inspect(connection).get_columns("runs")}
            assert "deadlock_subkind" not in {c["name"] for c in inspect(connection).get_columns("iterations")}
            summary = connection.execute(text("SELECT * FROM run_summary")).mappings().one()
            assert "trace_level" not in summary and summary["stored_iterations"] == 20
            assert connection.execute(text("SELECT count(*) FROM learning_curve")).scalar_one() == 20
            migrate.upgrade(connection, "0005")
            assert connection.execute(text("SELECT trace_level, stored_iterations FROM run_summary")).one() == ("full", 20)
            assert connection.execute(text("SELECT trace_level FROM runs")).scalar_one() is None
            assert connection.execute(text("SELECT count(deadlock_subkind) FROM iterations")).scalar_one() == 0
    finally:
        engine.dispose()


# -- audit and report ------------------------------------------------------------------------------

def test_audit_of_an_outcomes_run_replays_what_is_missing(tmp_path):
    """Every audit of a run stored with --trace outcomes works: what it lacks is replayed (tests/test_replay.py
    compares it with the full run's audit); the re-run command of the stored configuration is still exact."""
    db = tmp_path / "o.db"
    result = _cli("run", "--method", "e", "--hosv", "5", "--seed", "4", "--set", "convergence.max_iterations=12",
                  "--set", "learning.G=0.25", "--trace", "outcomes", "--db", str(db), "-q")
    assert result.exit_code == 0, result.output
    for args in ([], ["--last"], ["--kind", "b"]):
        result = _cli("audit", "--db", str(db), "--run", "1", *args)
        assert result.exit_code == 0, (args, result.output)
        assert "note: trace not stored; replayed from the configuration and seed" in result.output
    from truss_des.trace import rerun_command

    engine = create_engine(f"sqlite:///{db}")
    try:
        with engine.connect() as connection:
            stored = json.loads(connection.execute(text("SELECT config FROM runs")).scalar())
    finally:
        engine.dispose()
    words = shlex.split(rerun_command(stored))
    assert words[:2] == ["truss-des", "run"]
    sets = [words[i + 1] for i, w in enumerate(words) if w == "--set"]
    flags = {w: words[i + 1] for i, w in enumerate(words) if w in ("--method", "--hosv", "--seed")}
    again = load_config(None, {"learning.method": flags["--method"], "hosv": int(flags["--hosv"]),
                               "seed": int(flags["--seed"])}, sets)
    assert again.fingerprint() == load_config(
        None, {"learning.method": "e", "hosv": 5, "seed": 4},
        ["convergence.max_iterations=12", "learning.G=0.25"]).fingerprint()


def test_audit_of_an_iterations_run_lists_its_stored_deadlocks_and_replays_one(tmp_path):
    full, level = tmp_path / "f.db", tmp_path / "i.db"
    _store(str(full))
    _store(str(level), "iterations")
    listed = _cli("audit", "--db", str(level), "--run", "1", "--format", "json")
    assert listed.exit_code == 0 and listed.output == _cli("audit", "--db", str(full), "--run", "1",
                                                           "--format", "json").output
    result = _cli("audit", "--db", str(level), "--run", "1", "--last")
    assert result.exit_code == 0 and "note: trace not stored; replayed from the configuration and seed" in result.output


def test_report_and_the_study_work_on_outcomes_databases(tmp_path):
    from truss_des.report.report import FILES, write_report
    from truss_des.report.study import write_study

    full_db, outcomes_db = tmp_path / "full.db", tmp_path / "outcomes.db"
    run_sweep(tiny_spec(), str(full_db), workers=2)
    run_sweep(build_spec({"name": "tiny", "seeds": 2, "trace": "outcomes", "convergence": {"max_iterations": 8},
                          "grid": {"learning.method": ["c", "e"], "hosv": [3, 4]}}), str(outcomes_db), workers=2)
    write_report(str(full_db), tmp_path / "full")
    write_report(str(outcomes_db), tmp_path / "outcomes")
    for name in FILES:  # the same figures and tables: nothing of the report needs fired rules or deadlocks
        assert (tmp_path / "full" / name).read_bytes() == (tmp_path / "outcomes" / name).read_bytes(), name
    assert (tmp_path / "outcomes" / "deadlock_subkinds.csv").read_text().count("\n") > 1
    from truss_des.sweep.grid import load_preset

    smoke = build_spec(load_preset("reproduction-smoke"), trace="outcomes")
    study_db = tmp_path / "study.db"
    run_sweep(smoke, str(study_db), workers=2)
    result = write_study(str(study_db), tmp_path / "study", study="reproduction")
    assert result.files
    written = (tmp_path / "study" / "configs" / "reproduction-smoke.toml").read_text()
    assert 'trace = "outcomes"' in written  # regenerating the study stores it at its level again
    from truss_des.sweep.grid import load_spec

    assert build_spec(load_spec(tmp_path / "study" / "configs" / "reproduction-smoke.toml")).to_dict() == smoke.to_dict()


def test_the_docs_name_the_levels():
    root = Path(__file__).resolve().parents[1]
    schema = (root / "docs" / "schema.md").read_text(encoding="utf-8")
    sweep = (root / "docs" / "sweep.md").read_text(encoding="utf-8")
    for level in TRACE_LEVELS:
        assert f"`{level}`" in schema and level in sweep
    assert "--trace" in (root / "README.md").read_text(encoding="utf-8")
