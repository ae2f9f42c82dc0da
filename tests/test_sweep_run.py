"""Sweeps into real SQLite files: same results for any worker count, resumption, exactly-once storage."""

from __future__ import annotations

import os
import signal
import sqlite3
from pathlib import Path

import pytest
from sweep_support import assert_same_results, stored_runs, stored_trace, tiny_spec

from truss_des.config import ConfigError
from truss_des.db.store import open_store
from truss_des.sweep import expand, preview, run_sweep


def test_one_worker_and_two_workers_store_identical_runs_and_traces(tmp_path):
    spec = tiny_spec()
    one, two, local = tmp_path / "one.db", tmp_path / "two.db", tmp_path / "local.db"
    report_one = run_sweep(spec, str(one), workers=1)
    report_two = run_sweep(spec, str(two), workers=2)
    run_sweep(spec, str(local), executor="local")
    assert len(report_one.computed) == len(report_two.computed) == 8 and not report_two.failed
    assert len(stored_trace(one, "fired_rules")) > 0
    assert_same_results(one, two)
    assert_same_results(one, local)
    assert {o.key: o.summary for o in report_one.computed} == {o.key: o.summary for o in report_two.computed}


def test_a_second_sweep_reuses_every_complete_run_and_a_larger_grid_adds_only_the_new_ones(tmp_path):
    db = str(tmp_path / "r.db")
    first = run_sweep(tiny_spec(), db, executor="local")
    again = run_sweep(tiny_spec(), db, executor="local")
    assert len(first.computed) == 8 and not again.computed and len(again.plan.reused) == 8
    larger = run_sweep(tiny_spec(**{"learning.method": ["c", "e"], "hosv": [3, 4, 5]}), db, executor="local")
    assert len(larger.plan.reused) == 8 and len(larger.computed) == 4
    assert len(stored_runs(db)) == 12


def test_a_run_left_unfinished_by_a_crash_is_redone_and_stored_once(tmp_path):
    db = str(tmp_path / "crash.db")
    spec = tiny_spec()
    runs = expand(spec)
    with open_store(db) as store:  # what a crash leaves: a 'running' run with some iterations
        run_id = store.begin_run(runs[0].config, run_key=runs[0].key)
        store.begin_run(runs[1].config, run_key=runs[1].key)
        store.finish_run(run_id, None, "interrupted", 0.1)
    assert preview(spec, db).todo == runs
    report = run_sweep(spec, db, workers=2)
    assert len(report.computed) == 8
    stored = stored_runs(db)
    assert len(stored) == 8 and {row["status"] for row in stored.values()} == {"complete"}
    assert_same_results(db, _reference(tmp_path, spec))


def _reference(tmp_path, spec):
    path = tmp_path / "reference.db"
    if not path.exists():
        run_sweep(spec, str(path), executor="local")
    return path


def test_dry_run_preview_never_creates_the_database(tmp_path):
    db = tmp_path / "none.db"
    plan = preview(tiny_spec(), str(db))
    assert len(plan.todo) == 8 and not db.exists()


def test_zero_workers_is_refused_before_the_database_is_created(tmp_path):
    db = tmp_path / "zero.db"
    with pytest.raises(ConfigError, match="--workers"):
        run_sweep(tiny_spec(), str(db), workers=0)
    assert not db.exists()


def test_an_unknown_executor_or_a_dask_sweep_without_scheduler_is_refused_before_writing(tmp_path):
    db = tmp_path / "x.db"
    with pytest.raises(ConfigError, match="--executor"):
        run_sweep(tiny_spec(), str(db), executor="threads")
    with pytest.raises(ConfigError, match="--scheduler"):
        run_sweep(tiny_spec(), str(db), executor="dask")
    assert not db.exists()


def test_a_failing_run_is_recorded_as_failed_and_the_others_complete(tmp_path, monkeypatch):
    db = str(tmp_path / "fail.db")
    spec = tiny_spec()
    doomed = expand(spec)[3].key
    import truss_des.sweep.worker as worker

    real = worker.execute

    def bug(record, run):  # noqa: ARG001 - on_iteration signature
        if record.number == 2:
            raise RuntimeError("a model bug")

    def flaky(config, sink=None, on_iteration=None, *, sweep_id=None, run_key=None, stop=None):
        hook = bug if run_key == doomed else on_iteration
        return real(config, sink, hook, sweep_id=sweep_id, run_key=run_key, stop=stop)

    monkeypatch.setattr(worker, "execute", flaky)
    report = run_sweep(spec, db, executor="local")
    assert [o.key for o in report.failed] == [doomed] and "a model bug" in report.failed[0].error
    statuses = {key: row["status"] for key, row in stored_runs(db).items()}
    assert statuses.pop(doomed) == "failed" and set(statuses.values()) == {"complete"}
    monkeypatch.setattr(worker, "execute", real)
    assert len(run_sweep(spec, db, executor="local").computed) == 1  # the failed run is redone


def test_the_merged_database_passes_integrity_and_foreign_key_checks(tmp_path):
    db = tmp_path / "merged.db"
    run_sweep(tiny_spec(), str(db), workers=2)
    with sqlite3.connect(db) as connection:
        assert connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert connection.execute("PRAGMA foreign_key_check").fetchall() == []


def _pool_workers() -> list[int]:
    """This process's spawned pool workers, from /proc."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
            cmdline = (stat.parent / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue
        if ppid == os.getpid() and b"spawn_main" in cmdline:
            found.append(int(stat.parent.name))
    return found


@pytest.mark.skipif(not Path("/proc").exists(), reason="finds worker processes through /proc")
def test_a_pool_worker_killed_mid_sweep_has_its_runs_redone_and_every_run_is_stored_once(tmp_path):
    db = tmp_path / "lost.db"
    spec = tiny_spec(max_iterations=30)
    killed: list[int] = []

    def kill_a_worker(run, outcome) -> None:  # noqa: ARG001 - on_result signature
        if not killed:
            victims = _pool_workers()
            os.kill(victims[0], signal.SIGKILL)
            killed.append(victims[0])

    report = run_sweep(spec, str(db), workers=2, on_result=kill_a_worker)
    assert killed and len(report.computed) == 8 and not report.failed
    stored = stored_runs(db)
    assert len(stored) == 8 and {row["status"] for row in stored.values()} == {"complete"}
    assert_same_results(db, _reference(tmp_path, spec))
