"""RunStore: what a run leaves in the database, the run-key rules, whole iterations only, the
reinforcement formulas recoverable from the stored trace, and clear errors for unusable targets."""

from __future__ import annotations

import sqlite3
import sys

import pytest
from db_support import small_config

import truss_des
from truss_des.db.store import open_store
from truss_des.errors import StoreError
from truss_des.runner import execute
from truss_des.sim.learner import learn
from truss_des.sim.learning import clipped, deadlock_deltas


def rows(db, sql, *args):
    with sqlite3.connect(db) as connection:
        return connection.execute(sql, args).fetchall()


def test_a_stored_run_holds_every_iteration_fired_rule_deadlock_and_rule(tmp_path):
    """Row counts equal the records the simulation produced, and the summary columns are filled in."""
    db = tmp_path / "r.db"
    config = small_config()
    records, summary = learn(config)
    with open_store(db) as store:
        result = execute(config, store)
    run_id = result.run_id
    assert rows(db, "SELECT COUNT(*) FROM iterations WHERE run_id = ?", run_id)[0][0] == len(records)
    assert rows(db, "SELECT COUNT(*) FROM fired_rules")[0][0] == sum(r.fired_count for r in records)
    deadlocked = [r for r in records if r.deadlock is not None]
    assert rows(db, "SELECT COUNT(*) FROM deadlocks")[0][0] == len(deadlocked)
    assert rows(db, "SELECT COUNT(*) FROM deadlock_waits")[0][0] == sum(len(r.deadlock.waits) for r in deadlocked)
    assert rows(db, "SELECT COUNT(*) FROM rules")[0][0] == len(summary.rules)
    status, iterations, fingerprint, method, hosv, deadlocks = rows(
        db, "SELECT status, iterations, config_fingerprint, method, hosv, deadlocks FROM runs")[0]
    assert (status, iterations, fingerprint, method, hosv) == ("complete", summary.iterations,
                                                               config.fingerprint(), "e", 5)
    assert deadlocks == sum(summary.deadlocks_by_kind.values())
    first = records[0].fired[0]
    stored = rows(db, "SELECT hosv, order_i, sim_time, previous_action, location, beams_remain, connected, rule_id,"
                      " action, performed, position, strength_before, delta, strength_after FROM fired_rules"
                      " WHERE iteration = 1 ORDER BY hosv, order_i LIMIT 1")[0]
    assert stored == (first.hosv, first.order, first.time, *first.state.as_tuple(), first.rule_id, first.action,
                      int(first.performed), first.position, first.strength_before, first.delta, first.strength_after)


@pytest.mark.parametrize("method", ["a", "b", "c", "d", "e"])
def test_stored_deltas_of_a_deadlocked_iteration_follow_eqs_2_to_6_from_order_alone(tmp_path, method):
    """For every HOSV of every deadlocked iteration, the stored delta of the i-th fired rule is the
    method's formula at i (n = that HOSV's count), and strength_after = clip(strength_before + delta)."""
    db = tmp_path / "d.db"
    config = small_config(learning={"method": method})
    with open_store(db) as store:
        execute(config, store)
    groups = rows(db, "SELECT f.iteration, f.hosv, COUNT(*) FROM fired_rules f JOIN iterations i"
                      " ON i.run_id = f.run_id AND i.number = f.iteration WHERE i.outcome = 'deadlock'"
                      " GROUP BY f.iteration, f.hosv")
    assert groups, "the small run must contain deadlocked iterations"
    learning = config.learning
    for iteration, hosv, n in groups:
        expected = deadlock_deltas(method, n, learning.R, learning.G, learning.half)
        trace = rows(db, "SELECT order_i, rule_id, strength_before, delta, strength_after FROM fired_rules"
                         " WHERE iteration = ? AND hosv = ? ORDER BY order_i", iteration, hosv)
        assert [t[0] for t in trace] == list(range(1, n + 1))
        for order, rule_id, before, delta, after in trace:
            if rule_id is None:  # nothing matched: the HOSV stayed, nothing was reinforced
                assert delta == 0.0
                continue
            assert delta == pytest.approx(expected[order - 1], abs=1e-12)
            assert after == pytest.approx(clipped(before + delta, learning.clip), abs=1e-12)


def test_run_key_restarts_an_unfinished_run_and_refuses_a_complete_one(tmp_path):
    """A key whose run did not complete is replaced with all its rows; a completed key is an error."""
    db = tmp_path / "k.db"
    config = small_config()
    records, _ = learn(config)
    with open_store(db) as store:
        first = store.begin_run(config, run_key="case-1")
        for record in records[:3]:
            store.add_iteration(first, record)
        store.finish_run(first, None, "interrupted", 0.1)
        assert store.completed_run_keys(["case-1"]) == set()
        second = store.begin_run(config, run_key="case-1")
        assert rows(db, "SELECT COUNT(*) FROM iterations")[0][0] == 0  # the old run's rows are gone
        assert rows(db, "SELECT id, status FROM runs") == [(second, "running")]
        for record in records:
            store.add_iteration(second, record)
        store.finish_run(second, None, "complete", 0.2)
        assert store.completed_run_keys(["case-1", "case-2"]) == {"case-1"}
        with pytest.raises(StoreError, match="already stored complete"):
            store.begin_run(config, run_key="case-1")
    assert rows(db, "SELECT COUNT(*) FROM runs")[0][0] == 1


def test_sweeps_are_got_or_created_by_spec_and_summarised_per_run(tmp_path):
    """The same spec and root seed give the same sweep id; run_summaries lists the sweep's runs."""
    db = tmp_path / "s.db"
    with open_store(db) as store:
        sweep = store.begin_sweep("grid", {"hosv": [5], "seed": [0, 1]}, 42)
        assert store.begin_sweep("grid again", {"seed": [0, 1], "hosv": [5]}, 42) == sweep
        assert store.begin_sweep("grid", {"hosv": [5], "seed": [0, 1]}, 43) != sweep
        for seed in (0, 1):
            execute(small_config(seed=seed), store, sweep_id=sweep, run_key=f"seed-{seed}")
        summaries = store.run_summaries(sweep)
    assert [s["run_key"] for s in summaries] == ["seed-0", "seed-1"]
    assert all(s["status"] == "complete" and s["iterations"] for s in summaries)


def test_an_interrupted_run_keeps_only_whole_iterations_and_says_interrupted(tmp_path):
    """Ctrl-C in the middle of a run: the status is 'interrupted' and every stored iteration is complete."""
    db = tmp_path / "i.db"
    config = small_config()
    calls = []

    def interrupt_at_five(record, run):
        calls.append(record.number)
        if record.number == 5:
            raise KeyboardInterrupt

    with open_store(db, batch_rows=1) as store, pytest.raises(KeyboardInterrupt):
        execute(config, store, interrupt_at_five)
    assert rows(db, "SELECT status FROM runs") == [("interrupted",)]
    stored = rows(db, "SELECT number, fired_count FROM iterations ORDER BY number")
    assert [n for n, _ in stored] == [1, 2, 3, 4, 5]
    for number, fired_count in stored:
        assert rows(db, "SELECT COUNT(*) FROM fired_rules WHERE iteration = ?", number)[0][0] == fired_count


def test_a_failing_write_rolls_back_the_whole_batch(tmp_path):
    """If writing a batch fails, none of its iterations are stored (no half-written iteration)."""
    db = tmp_path / "f.db"
    config = small_config()
    records, _ = learn(config)
    with open_store(db) as store:
        run_id = store.begin_run(config)
        store.add_iteration(run_id, records[0])
        store.add_iteration(run_id, records[0])  # the same iteration twice: the batch violates the key
        with pytest.raises(StoreError):
            store.flush()
        store._writer.written()  # drop the bad batch
        store.finish_run(run_id, None, "failed", 0.0)
    assert rows(db, "SELECT COUNT(*) FROM iterations")[0][0] == 0
    assert rows(db, "SELECT COUNT(*) FROM fired_rules")[0][0] == 0


def test_loaders_return_dataframes_filtered_by_column(tmp_path):
    """The pandas loaders read each table with equality and list filters, without modifying the file."""
    db = tmp_path / "l.db"
    with open_store(db) as store:
        run_id = execute(small_config(), store).run_id
    runs = truss_des.load_runs(db, method="e")
    assert list(runs["id"]) == [run_id]
    iterations = truss_des.load_iterations(db, run_id)
    fired = truss_des.load_fired_rules(db, run_id, iteration=[1, 2])
    assert set(fired["iteration"]) == {1, 2}
    assert len(fired) == iterations.set_index("number").loc[[1, 2], "fired_count"].sum()
    deadlocks = truss_des.load_deadlocks(db, run_id)
    waits = truss_des.load_waits(db, run_id, iteration=int(deadlocks["iteration"].iloc[0]))
    assert len(waits) == 5
    assert len(truss_des.load_rules(db, run_id, hosv=0)) > 0
    with pytest.raises(ValueError, match="no column"):
        truss_des.load_runs(db, colour="red")
    with pytest.raises(StoreError, match="no database"):
        truss_des.load_runs(tmp_path / "missing.db")


def test_open_store_refuses_unusable_targets_with_clear_messages(tmp_path):
    """Missing directory, a directory, a non-database file, a corrupt file, a read-only database."""
    with pytest.raises(StoreError, match="does not exist"):
        open_store(tmp_path / "nowhere" / "r.db")
    with pytest.raises(StoreError, match="is a directory"):
        open_store(tmp_path)
    text = tmp_path / "notes.db"
    text.write_text("these are my notes, not a database\n")
    with pytest.raises(StoreError, match="not a SQLite database"):
        open_store(text)
    corrupt = tmp_path / "corrupt.db"
    open_store(corrupt).close()
    data = bytearray(corrupt.read_bytes())
    data[100:4096] = b"\xff" * (4096 - 100)  # keep the header, destroy the schema page
    corrupt.write_bytes(bytes(data))
    with pytest.raises(StoreError, match="corrupt|not a SQLite database"):
        open_store(corrupt)
    good = tmp_path / "good.db"
    open_store(good).close()
    with pytest.raises(StoreError, match="read-only"):
        open_store(f"sqlite:///file:{good}?mode=ro&uri=true")


def test_unreachable_postgresql_is_a_store_error_without_the_password():
    """A server that is not there gives one line naming the host, and the password is never shown."""
    with pytest.raises(StoreError) as caught:
        open_store("postgresql+psycopg://postgres:hunter2secret@127.0.0.1:1/test")
    assert "hunter2secret" not in str(caught.value)
    assert "cannot connect" in str(caught.value)


def test_missing_postgres_driver_names_the_extra(monkeypatch):
    """Without psycopg installed the error says which extra to install."""
    monkeypatch.setitem(sys.modules, "psycopg", None)
    with pytest.raises(StoreError, match=r"pip install 'truss-des\[postgres\]'"):
        open_store("postgresql+psycopg://postgres:pw@127.0.0.1:5432/test")
