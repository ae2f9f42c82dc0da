"""A sweep on a real Dask cluster (a scheduler and two worker processes started here) into PostgreSQL.

PostgreSQL is the server at 127.0.0.1:5432 (user postgres, database test; override with
``TRUSS_DES_TEST_POSTGRES``). Each test gets its own database on that server, dropped afterwards. When
the server is unreachable these tests skip on a developer machine but FAIL when ``CI`` is set: a
silently skipped integration test is a test that does not exist.
"""

from __future__ import annotations

import os
import signal
import socket
import threading
import time
import uuid
import warnings

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url
from sweep_support import POSTGRES_URL, assert_same_results, stored_runs, tiny_spec

from truss_des.sweep import run_sweep
from truss_des.sweep.grid import build_spec


def _server_or_fail() -> None:
    engine = create_engine(POSTGRES_URL)
    try:
        with engine.connect() as connection:
            connection.execute(text("SELECT 1"))
    except Exception as exc:  # noqa: BLE001 - any reason the server cannot be used
        if os.environ.get("CI"):
            pytest.fail(f"PostgreSQL at {make_url(POSTGRES_URL).render_as_string()} is unreachable in CI: {exc}")
        pytest.skip(f"PostgreSQL unreachable: {exc}")
    finally:
        engine.dispose()


@pytest.fixture
def postgres_db():
    """A fresh, empty PostgreSQL database for one test."""
    _server_or_fail()
    name = f"truss_sweep_{uuid.uuid4().hex[:10]}"
    admin = create_engine(POSTGRES_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as connection:
        connection.execute(text(f'CREATE DATABASE "{name}"'))
    url = make_url(POSTGRES_URL).set(database=name).render_as_string(hide_password=False)
    try:
        yield url
    finally:
        with admin.connect() as connection:
            connection.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


# The scheduler always serves HTTP (health, metrics; the dashboard too when bokeh is installed), and
# ``dashboard_address=None`` does not turn that off: it falls back to port 8787, and a second test run on
# the same machine then fails in setup with "Port 8787 is already in use" (a warning, an error here).
# A port chosen by the system, on the loopback interface only, lets any number of runs share a machine.
CLUSTER_OPTIONS = {"threads_per_worker": 1, "dashboard_address": "127.0.0.1:0", "silence_logs": 40}


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, processes=True, **CLUSTER_OPTIONS) as local:
        yield local


def test_the_test_cluster_starts_while_another_holds_port_8787():
    """Two test runs on one machine: the second one's cluster must not need the first one's port."""
    distributed = pytest.importorskip("distributed")
    with socket.socket() as holder:
        try:
            holder.bind(("127.0.0.1", 8787))
            holder.listen()
        except OSError:
            pass  # something on this machine already holds it: the situation under test
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # "Port 8787 is already in use" is a UserWarning
            with distributed.LocalCluster(n_workers=1, processes=False, **CLUSTER_OPTIONS) as local:
                assert local.scheduler.http_server.port != 8787


def test_a_dask_sweep_into_postgresql_equals_the_process_pool_into_sqlite(tmp_path, cluster, postgres_db):
    spec = tiny_spec()
    pool_db = tmp_path / "pool.db"
    run_sweep(spec, str(pool_db), workers=2)
    report = run_sweep(spec, postgres_db, executor="dask", scheduler=cluster.scheduler_address)
    assert len(report.computed) == 8 and not report.failed
    assert {o.worker for o in report.computed} and all(o.run_id for o in report.computed)  # workers wrote
    assert_same_results(pool_db, postgres_db)
    again = run_sweep(spec, postgres_db, executor="dask", scheduler=cluster.scheduler_address)
    assert not again.computed and len(again.plan.reused) == 8


def test_a_process_pool_into_postgresql_has_every_worker_write_its_own_runs(tmp_path, postgres_db):
    spec = tiny_spec()
    report = run_sweep(spec, postgres_db, workers=2)
    assert len(report.computed) == 8 and all(o.run_id for o in report.computed)
    assert len({o.worker for o in report.computed}) >= 1
    local = tmp_path / "local.db"
    run_sweep(spec, str(local), executor="local")
    assert_same_results(local, postgres_db)


def test_a_dask_sweep_into_sqlite_is_written_by_the_sweep_process_alone(tmp_path, cluster):
    spec = tiny_spec()
    dask_db, pool_db = tmp_path / "dask.db", tmp_path / "pool.db"
    report = run_sweep(spec, str(dask_db), executor="dask", scheduler=cluster.scheduler_address)
    assert len(report.computed) == 8
    run_sweep(spec, str(pool_db), executor="local")
    assert_same_results(dask_db, pool_db)


def test_a_dask_worker_killed_mid_run_has_its_run_redone_and_stored_once(tmp_path, cluster, postgres_db):
    """SIGKILL the worker process computing a run; Dask reschedules it and the database holds it once."""
    from distributed import Client

    spec = build_spec({"seeds": 1, "convergence": {"max_iterations": 150},
                       "grid": {"learning.method": ["c", "e"], "hosv": [6]}})
    killed: list[str] = []
    with Client(cluster.scheduler_address, set_as_default=False) as client:
        pids = client.run(os.getpid)

        def kill_the_first_busy_worker() -> None:
            stop = time.monotonic() + 60
            while time.monotonic() < stop:
                for address, keys in client.processing().items():
                    if keys and address in pids:
                        time.sleep(0.2)  # let it begin the run in the database
                        os.kill(pids[address], signal.SIGKILL)
                        killed.append(address)
                        return
                time.sleep(0.01)

        killer = threading.Thread(target=kill_the_first_busy_worker)
        killer.start()
        report = run_sweep(spec, postgres_db, executor="dask", scheduler=cluster.scheduler_address)
        killer.join()
    assert killed, "no worker was killed: the test did not test anything"
    assert len(report.computed) == 2 and not report.failed
    runs = stored_runs(postgres_db)  # raises if a run is stored twice
    assert len(runs) == 2 and {row["status"] for row in runs.values()} == {"complete"}
    reference = tmp_path / "reference.db"
    run_sweep(spec, str(reference), executor="local")
    assert_same_results(reference, postgres_db)
