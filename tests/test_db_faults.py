"""Faults in the database (issue 15): the faults table, deadlock_waits.fault, runs.impossible_*, the audit's
verdict and JSON, the CLI's errors, and migration 0009 on SQLite and PostgreSQL."""

from __future__ import annotations

import json

import pytest
from db_support import backend_url, pg_schema_url  # noqa: F401 - used through backend_url
from sqlalchemy import create_engine, inspect, text
from test_audit_support import store_run, team
from typer.testing import CliRunner

from truss_des.audit import audit_iteration
from truss_des.cli.main import app
from truss_des.db.store import open_store
from truss_des.sim.learner import LearningRun
from truss_des.config import build_config

STOPPED_HOLDER = {"hosv": 3, "truss": {"triangles": 1}, "iteration": {"deadlock_period": 5},
                  "faults": {"events": [{"hosv": 0, "iteration": 1, "step": 1, "mode": "stop"}]}}


def cli(*args: str):
    return CliRunner().invoke(app, list(args), env={"COLUMNS": "200"})


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    """Run 1: the scripted team whose holder HOSV 0 stops at step 1 with beam 0 (tests/test_sim_faults.py)."""
    path = tmp_path_factory.mktemp("faults") / "faults.db"
    store_run(path, STOPPED_HOLDER, team("builder", "builder", "connector"))
    return path


def rows(path, query: str) -> list[tuple]:
    engine = create_engine(f"sqlite:///{path}")
    try:
        with engine.connect() as connection:
            return [tuple(r) for r in connection.execute(text(query))]
    finally:
        engine.dispose()


def test_the_fault_and_the_waits_naming_it_are_stored(db):
    assert rows(db, "SELECT run_id, iteration, hosv, event, step, mode, origin, holding, place, position "
                    "FROM faults") == [(1, 1, 0, "strike", 1, "stop", "listed", 0, "space at cell 1", 1)]
    assert rows(db, "SELECT hosv, fault, waiting_for, blocked_by FROM deadlock_waits ORDER BY hosv") == [
        (0, "stop", None, None), (1, None, "connection", "0,2"), (2, None, "beams", "0")]


def test_the_run_says_the_truss_became_impossible(db):
    ((at, reason, iterations),) = rows(db, "SELECT impossible_at, impossible_reason, iterations FROM runs")
    assert (at, iterations) == (1, 1)
    assert reason == "HOSV 0 stopped for good carrying beam 0 short of its location: the beam can never be placed"


def test_the_audit_verdict_names_the_failed_hosv_and_who_waits_for_it(db):
    result = cli("audit", "--db", str(db), "--run", "1", "--iteration", "1")
    assert result.exit_code == 0, result.output
    assert "fault: HOSV 0 stopped at step 1 of iteration 1 holding beam 0 at space at cell 1; HOSVs 1, 2 wait for it" \
        in result.output
    verdict = audit_iteration(db, 1, 1).verdict
    assert verdict.consistent  # classified without the wreck, as the simulation did


def test_the_audit_json_carries_the_faults(db):
    result = cli("audit", "--db", str(db), "--run", "1", "--iteration", "1", "--format", "json")
    assert result.exit_code == 0, result.output
    (note,) = json.loads(result.output)["verdict"]["faults"]
    assert note == {"hosv": 0, "mode": "stop", "iteration": 1, "step": 1, "holding": 0, "place": "space at cell 1",
                    "parameters": {}, "waited_by": [1, 2],
                    "sentence": "HOSV 0 stopped at step 1 of iteration 1 holding beam 0 at space at cell 1; "
                                "HOSVs 1, 2 wait for it"}


def test_ongoing_faults_are_stored_each_iteration_with_their_parameters(tmp_path):
    data = {"hosv": 3, "truss": {"triangles": 1},
            "faults": {"events": [{"hosv": 2, "iteration": 2, "mode": "slow", "factor": 3.0, "recover_after": 2}]}}
    path = tmp_path / "slow.db"
    store_run(path, data, team("builder", "builder", "connector"), iterations=4)
    assert rows(path, "SELECT iteration, hosv, event, step, mode, factor, recover_after FROM faults") == [
        (2, 2, "strike", 0, "slow", 3.0, 2), (3, 2, "ongoing", 0, "slow", 3.0, 2), (4, 2, "recover", 0, "slow", 3.0, 2)]


def test_a_bad_fault_is_refused_with_exit_2_and_nothing_written(tmp_path):
    path = tmp_path / "never.db"
    result = cli("run", "--hosv", "5", "--db", str(path), "--set", 'faults.events=[{hosv=5, iteration=3, mode="stop"}]')
    assert result.exit_code == 2
    assert "faults.events[0].hosv = 5: no such HOSV; allowed 0..4 (hosv = 5)" in result.output
    assert not path.exists()
    result = cli("run", "--db", str(path), "--set", "faults.rate=2")
    assert result.exit_code == 2 and "faults.rate" in result.output and not path.exists()


def test_the_cli_says_the_task_is_impossible(tmp_path):
    result = cli("run", "--hosv", "3", "--no-store", "--set", "truss.triangles=1", "--set", "convergence.max_iterations=9",
                 "--set", 'faults.events=[{hosv=1, iteration=2, mode="leave"}]')
    assert result.exit_code == 0, result.output
    assert "task impossible" in result.output and "only 2 HOSVs still work" in result.output


def test_a_sweep_grid_over_faults(tmp_path):
    """`faults.events` is a grid field; each point's fault is stored with its run."""
    spec = tmp_path / "grid.toml"
    spec.write_text('name = "fault-grid"\nseeds = 1\n[convergence]\nmax_iterations = 6\n[grid]\nhosv = [5]\n'
                    '"faults.events" = [[{hosv = 0, iteration = 2, step = 5, mode = "leave"}], '
                    '[{hosv = 1, iteration = 3, mode = "sensor", field = "location", value = 0}]]\n')
    path = tmp_path / "grid.db"
    result = cli("sweep", "--config", str(spec), "--db", str(path), "--workers", "1", "--quiet")
    assert result.exit_code == 0, result.output
    assert rows(path, "SELECT hosv, mode, field, value FROM faults WHERE event = 'strike' ORDER BY hosv") == [
        (0, "leave", None, None), (1, "sensor", "location", 0)]


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_migration_0009_goes_down_to_0006_and_up_again(tmp_path, request, backend):
    from alembic import command

    from truss_des.db import migrate

    url = backend_url(backend, tmp_path, request)
    run = LearningRun(build_config(STOPPED_HOLDER), team("builder", "builder", "connector"))
    with open_store(url) as store:
        run_id = store.begin_run(run.config)
        store.add_iteration(run_id, run.step())
        store.finish_run(run_id, run.summary(), "complete", 0.0)
    engine = create_engine(url)
    try:
        with engine.connect() as connection:
            assert migrate.current(connection) == migrate.head()
            assert connection.execute(text("SELECT count(*) FROM faults")).scalar_one() == 1
            command.downgrade(migrate.alembic_config(connection), "0006")
            connection.commit()
            assert "faults" not in inspect(connection).get_table_names()
            assert "fault" not in {c["name"] for c in inspect(connection).get_columns("deadlock_waits")}
            assert "impossible_at" not in {c["name"] for c in inspect(connection).get_columns("runs")}
            assert connection.execute(text("SELECT count(*) FROM frozen_runs")).scalar_one() == 0  # views intact
            migrate.upgrade(connection, "0009")
            connection.commit()
            assert connection.execute(text("SELECT count(*) FROM faults")).scalar_one() == 0
            assert connection.execute(text("SELECT impossible_at FROM runs")).scalar_one() is None
            assert connection.execute(text("SELECT count(fault) FROM deadlock_waits")).scalar_one() == 0
    finally:
        engine.dispose()
