"""The ``optima`` table: a stored optimum round-trips on SQLite and PostgreSQL, and migration 0008 goes up and down."""

from __future__ import annotations

import json

import pytest
from db_support import backend_url
from sqlalchemy import create_engine, inspect, text
from typer.testing import CliRunner

from truss_des.cli.main import app
from truss_des.config import build_config
from truss_des.db import migrate
from truss_des.db.database import Database
from truss_des.db.loaders import load_optima
from truss_des.optimum import store
from truss_des.optimum.optimum import compute

COLUMNS = ["id", "hosv", "geometry", "config_fingerprint", "steps", "bound_kind", "lower_bound", "schedule",
           "created_at"]


@pytest.fixture(scope="module")
def four() -> object:
    """The exact optimum of one Warren triangle with four HOSVs (4 steps, found at once)."""
    return compute(build_config({"hosv": 4, "truss": {"triangles": 1}}), time_limit=60)


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_an_optimum_round_trips_through_the_table(tmp_path, request, backend, four):
    url = backend_url(backend, tmp_path, request)
    row_id = store.save(url, four)
    found = store.find(url, four.config_fingerprint, time_limit=60)
    assert found is not None and found.reused
    assert (found.hosv, found.geometry, found.steps, found.bound_kind, found.lower_bound, found.schedule) == (
        4, "warren", 4, "exact", 4, four.schedule)
    assert found.world == four.world
    with Database.of(url).connect() as connection:
        frame = store.load_optima(connection)
    assert list(frame.columns[:len(COLUMNS)]) == COLUMNS
    assert frame["id"].tolist() == [row_id]
    assert json.loads(frame["schedule"][0]) == four.schedule
    assert load_optima(url)["steps"].tolist() == [4]


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_storing_the_same_world_again_replaces_its_row(tmp_path, request, backend, four):
    url = backend_url(backend, tmp_path, request)
    store.save(url, four)
    store.save(url, four)
    assert len(load_optima(url)) == 1


def test_a_bound_is_reused_only_by_a_request_with_no_longer_time_limit(tmp_path, four):
    """An exact row answers any request; a row of bounds only requests that would not search longer."""
    from dataclasses import replace

    db = tmp_path / "o.db"
    store.save(db, replace(four, bound_kind="upper", lower_bound=3, time_limit=10.0))
    assert store.find(db, four.config_fingerprint, time_limit=10.0) is not None
    assert store.find(db, four.config_fingerprint, time_limit=11.0) is None
    assert store.find(db, "0" * 16, time_limit=1.0) is None
    assert store.find(tmp_path / "missing.db", four.config_fingerprint, time_limit=1.0) is None
    assert not (tmp_path / "missing.db").exists()


def test_the_command_stores_one_row_and_a_second_call_reuses_it(tmp_path):
    db = tmp_path / "o.db"
    runner = CliRunner()
    args = ["optimum", "--hosv", "4", "--set", "truss.triangles=1", "--db", str(db)]
    first = runner.invoke(app, args)
    second = runner.invoke(app, args)
    assert first.exit_code == second.exit_code == 0
    assert "stored earlier, reused" in second.output and "reused" not in first.output
    frame = load_optima(db)
    assert frame[["hosv", "geometry", "steps", "bound_kind", "lower_bound"]].values.tolist() == [
        [4, "warren", 4, "exact", 4]]


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_migration_0008_creates_optima_and_its_downgrade_drops_it(tmp_path, request, backend):
    url = backend_url(backend, tmp_path, request)
    engine = create_engine(url)
    try:
        with engine.connect() as connection:
            migrate.upgrade(connection, "0006")
            assert "optima" not in inspect(connection).get_table_names()
            migrate.upgrade(connection, "0008")
            assert "optima" in inspect(connection).get_table_names()
            names = [c["name"] for c in inspect(connection).get_columns("optima")]
            assert names[:len(COLUMNS)] == COLUMNS
            connection.commit()
            with pytest.raises(Exception, match="(?i)bound_kind|check"):
                with connection.begin():
                    connection.execute(text(
                        "INSERT INTO optima (hosv, geometry, config_fingerprint, bound_kind, lower_bound, created_at,"
                        " triangles, config, time_limit, solve_seconds, expanded, model_revision, package_version)"
                        " VALUES (5, 'warren', 'x', 'maybe', 3, CURRENT_TIMESTAMP, 6, '{}', 1, 1, 0, 3, 'v')"))
            from alembic import command

            command.downgrade(migrate.alembic_config(connection), "0006")
            connection.commit()
            assert "optima" not in inspect(connection).get_table_names()
    finally:
        engine.dispose()
