"""The sweep's cleanup after Ctrl-C/SIGTERM (``_Delivery.salvage``), made to happen deterministically.

A stop can land while a run is being finished: in a worker's ``finish_run('complete')`` (its transaction
rolls back, then closing the store writes the buffered iterations: the run is left ``running`` with every
iteration stored and no summary), or in the sweep process while it merges a finished run (the row
``begin_run`` made is left ``running`` with nothing in it, the run's file still in the scratch directory).
After the cleanup no row of the sweep is ``running``, every ``interrupted`` row carries the exact number
of iterations stored for it, a finished run is stored ``complete``, and the same sweep then completes
with results identical to an uninterrupted one. On a real SQLite file and on the PostgreSQL server.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from db_support import pg_url  # noqa: F401 - fixture
from sqlalchemy import create_engine, text
from sweep_support import assert_same_results, tiny_spec

from truss_des.db import merge as merges
from truss_des.db.store import open_store
from truss_des.runner import execute
from truss_des.sim.learner import LearningRun
from truss_des.sweep import expand, run_sweep
from truss_des.sweep.sweep import _Delivery

SPEC = tiny_spec(max_iterations=12)  # 8 runs; none converges within 12 iterations, so each stores 12


def rows(db) -> dict[str, tuple]:
    """run key -> (status, iterations column, iterations stored, converged) for every run of ``db``."""
    engine = create_engine(db if not isinstance(db, Path) else f"sqlite:///{db}")
    try:
        with engine.connect() as connection:
            found = connection.execute(text(
                "SELECT run_key, status, iterations, (SELECT count(*) FROM iterations i WHERE i.run_id = runs.id), "
                "converged FROM runs")).all()
    finally:
        engine.dispose()
    return {key: (status, iterations, stored, converged) for key, status, iterations, stored, converged in found}


def stopped_while_finishing(target, config, key: str, sweep_id: int | None) -> None:
    """Store ``config``'s run as a worker leaves it when SIGTERM's KeyboardInterrupt lands in its
    ``finish_run('complete')``: that transaction is rolled back, the interrupt leaves ``execute`` (the run
    is over, so nothing marks it), and closing the store writes the iterations still buffered."""
    with open_store(target) as store:
        finish = store.finish_run

        def finish_run(run_id, summary, status, wall_time):
            if status == "complete":
                raise KeyboardInterrupt
            finish(run_id, summary, status, wall_time)

        store.finish_run = finish_run
        with pytest.raises(KeyboardInterrupt):
            execute(config, store, sweep_id=sweep_id, run_key=key)


def interrupted_at(target, config, key: str, sweep_id: int | None, number: int) -> None:
    """A run its worker stopped in iteration ``number``: it marks itself 'interrupted' with its count."""
    def stop(record, run):  # noqa: ARG001 - on_iteration signature
        if record.number == number:
            raise KeyboardInterrupt

    with open_store(target, batch_rows=1) as store, pytest.raises(KeyboardInterrupt):
        execute(config, store, stop, sweep_id=sweep_id, run_key=key)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("reference") / "reference.db"
    run_sweep(SPEC, str(path), executor="local")
    return path


def test_sqlite_a_run_its_worker_was_stopped_finishing_is_marked_interrupted_with_every_stored_iteration(
        tmp_path, reference):
    db, scratch = tmp_path / "main.db", tmp_path / "scratch"
    scratch.mkdir()
    runs = expand(SPEC)
    finished, delivered, cut, untouched = runs[0], runs[1], runs[2], runs[3]
    stopped_while_finishing(scratch / f"run-{finished.key}-1-1.db", finished.config, finished.key, None)
    with open_store(scratch / f"received-{delivered.key}.db") as part:  # a whole run whose merge was cut short
        execute(delivered.config, part, run_key=delivered.key)
    interrupted_at(scratch / f"run-{cut.key}-2-1.db", cut.config, cut.key, None, 5)
    with open_store(db) as store:
        sweep_id = store.begin_sweep(SPEC.name, SPEC.to_dict(), SPEC.root_seed)
        store.begin_run(delivered.config, sweep_id=sweep_id, run_key=delivered.key)  # the merge's 'running' row
        by_key = {run.key: run for run in runs}
        _Delivery(store, sweep_id, by_key, scratch).salvage([run.key for run in runs[:3]])
    stored = rows(db)
    assert stored[finished.key] == ("interrupted", 12, 12, None), stored  # all of it stored, but not finished
    assert stored[delivered.key] == ("complete", 12, 12, 0), stored  # its file holds it complete: kept
    assert stored[cut.key] == ("interrupted", 5, 5, 0), stored
    assert untouched.key not in stored and len(stored) == 3
    report = run_sweep(SPEC, str(db), workers=2)  # resume: redo the interrupted runs, keep the complete one
    assert [run.key for run in report.plan.reused] == [delivered.key] and len(report.computed) == 7
    assert_same_results(db, reference)


def test_postgresql_a_run_left_running_is_marked_interrupted_with_its_count_and_the_sweep_resumes(
        pg_url, reference):  # noqa: F811
    db = pg_url.render_as_string(hide_password=False)
    runs = expand(SPEC)
    finished, cut, done = runs[0], runs[1], runs[2]
    with open_store(db) as store:
        sweep_id = store.begin_sweep(SPEC.name, SPEC.to_dict(), SPEC.root_seed)
    stopped_while_finishing(db, finished.config, finished.key, sweep_id)
    interrupted_at(db, cut.config, cut.key, sweep_id, 7)
    with open_store(db) as store:
        execute(done.config, store, sweep_id=sweep_id, run_key=done.key)
    assert rows(db)[finished.key] == ("running", None, 12, None)
    keys = [run.key for run in runs[:3]]
    with open_store(db) as store:
        cleanup = _Delivery(store, sweep_id, {run.key: run for run in runs}, Path("/nonexistent"))
        cleanup.salvage(keys, mark_running=False)  # Dask workers go on writing their runs: not touched
        assert rows(db)[finished.key][0] == "running"
        cleanup.salvage(keys)
    stored = rows(db)
    assert stored == {finished.key: ("interrupted", 12, 12, None), cut.key: ("interrupted", 7, 7, 0),
                      done.key: ("complete", 12, 12, 0)}, stored
    report = run_sweep(SPEC, db, workers=2)
    assert [run.key for run in report.plan.reused] == [done.key] and len(report.computed) == 7
    assert_same_results(db, reference)


def test_mark_interrupted_counts_buffered_iterations_and_touches_only_running_rows(tmp_path):
    db = tmp_path / "mark.db"
    runs = expand(SPEC)
    interrupted_at(db, runs[1].config, runs[1].key, None, 3)
    with open_store(db) as store:
        run_id = store.begin_run(runs[0].config, run_key=runs[0].key)
        for record, _ in zip(LearningRun(runs[0].config), range(4)):
            store.add_iteration(run_id, record)  # buffered (not due yet): written and counted by the marking
        assert store.mark_interrupted([run.key for run in runs]) == 1
        assert store.mark_interrupted([runs[0].key]) == 0
    assert rows(db) == {runs[0].key: ("interrupted", 4, 4, None), runs[1].key: ("interrupted", 3, 3, 0)}


def test_the_cleanup_marks_through_a_connection_of_its_own_when_the_store_cannot(tmp_path):
    db = tmp_path / "own.db"
    runs = expand(SPEC)
    stopped_while_finishing(db, runs[0].config, runs[0].key, None)
    store = open_store(db)
    store._conn.close()  # as if the interruption had left the store's connection unusable
    try:
        _Delivery(store, None, {run.key: run for run in runs}, tmp_path).salvage([runs[0].key])
    finally:
        store.engine.dispose()
    assert rows(db) == {runs[0].key: ("interrupted", 12, 12, None)}


@pytest.mark.parametrize("transport", ["file", "bytes"])
@pytest.mark.parametrize("when", ["before", "after"], ids=["before-commit", "after-commit"])
def test_a_stop_while_the_sweep_process_merges_a_finished_run_keeps_it_complete(
        tmp_path, monkeypatch, reference, transport, when):
    """SIGTERM's KeyboardInterrupt in the sweep process while it merges the first finished run, before or
    after the merge commits: that run ends up complete, the runs in the workers interrupted with their
    count, nothing 'running'; the same sweep then completes identically."""
    db = tmp_path / "merge.db"
    merge, merged = merges.merge_run, []

    def interrupted_merge(main, part, run_id):
        if merged:
            return merge(main, part, run_id)
        merged.append(Path(part).name.split("-")[1].removesuffix(".db"))  # run-<key>-..., received-<key>.db
        if when == "after":
            merge(main, part, run_id)
        raise KeyboardInterrupt

    monkeypatch.setattr(merges, "merge_run", interrupted_merge)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(SPEC, str(db), workers=2, transport=transport)
    assert merged, "no run was merged"
    stored = rows(db)
    assert stored[merged[0]][0] == "complete", stored
    for status, iterations, count, _ in stored.values():
        assert status in ("complete", "interrupted") and iterations == count, stored
    monkeypatch.setattr(merges, "merge_run", merge)
    report = run_sweep(SPEC, str(db), workers=2)
    assert len(report.plan.reused) == sum(status == "complete" for status, *_ in stored.values())
    assert_same_results(db, reference)
