"""The background writer (``open_store(..., background=True)``, what ``truss-des run`` uses): the same rows
as the in-process writer on SQLite and PostgreSQL, a failure in the writer process raised in the main
process, and interruptions — Ctrl-C, a cut hand-over, SIGKILL — leaving whole iterations only, a status
that says how far the run got, and no writer process behind."""

from __future__ import annotations

import contextlib
import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from proc_support import alive, children
from db_support import dump, pg_schema_url, small_config

from truss_des.db import background as background_module
from truss_des.db.store import open_store
from truss_des.errors import StoreError
from truss_des.runner import execute
from truss_des.sim.learner import learn

EXE = str(Path(sys.executable).with_name("truss-des"))
ENDLESS = ["--set", "convergence.max_iterations=1000000", "--quiet"]


def store_sweep_run(target, *, background: bool) -> None:
    """One small run in a sweep, in batches of ~500 rows so the writer process gets many of them."""
    with open_store(target, background=background, batch_rows=500) as store:
        assert (store._background is not None) == background
        sweep = store.begin_sweep("same", {"seed": [3]}, 3)
        execute(small_config(seed=3), store, sweep_id=sweep, run_key="same-3")


def assert_same_dump(first, second) -> None:
    a, b = dump(first), dump(second)
    assert a["fired_rules"] and a["deadlock_waits"], "the run must have stored a trace with deadlocks"
    for table in a:
        assert b[table] == a[table], table


def test_background_and_in_process_writers_store_identical_rows_in_sqlite(tmp_path):
    """Every table, row by row (ids and clock times aside), is the same with and without the writer process."""
    store_sweep_run(tmp_path / "in.db", background=False)
    store_sweep_run(tmp_path / "bg.db", background=True)
    assert_same_dump(f"sqlite:///{tmp_path / 'in.db'}", f"sqlite:///{tmp_path / 'bg.db'}")


def test_background_and_in_process_writers_store_identical_rows_in_postgresql(tmp_path):
    """The same on PostgreSQL (two private schemas), and both equal the SQLite in-process rows."""
    store_sweep_run(tmp_path / "in.db", background=False)
    for in_process in pg_schema_url():
        for background in pg_schema_url():
            store_sweep_run(in_process, background=False)
            store_sweep_run(background, background=True)
            assert_same_dump(in_process, background)
            assert_same_dump(f"sqlite:///{tmp_path / 'in.db'}", background)


def rows(db, sql, *args):
    with sqlite3.connect(db) as connection:
        return connection.execute(sql, args).fetchall()


def assert_whole_iterations(db) -> list[int]:
    """Integrity ok, every stored iteration has all its fired rules; returns the stored iteration numbers."""
    with sqlite3.connect(db, timeout=30) as connection:
        assert connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert connection.execute("PRAGMA foreign_key_check").fetchall() == []
        assert connection.execute(
            "SELECT count(*) FROM iterations i WHERE i.fired_count != (SELECT count(*) FROM fired_rules f "
            "WHERE f.run_id = i.run_id AND f.iteration = i.number)").fetchone()[0] == 0
        return [n for (n,) in connection.execute("SELECT number FROM iterations ORDER BY number")]


def test_a_failure_in_the_writer_process_is_a_store_error_in_the_main_process(tmp_path):
    """A table dropped under the writer: the next store call raises its StoreError; the run is then
    recorded 'failed' with the iterations actually stored (none), and close() does not raise it again."""
    db = tmp_path / "dropped.db"
    config = small_config()
    records, _ = learn(config)
    with open_store(db, background=True, batch_rows=1) as store:
        run_id = store.begin_run(config)
        with sqlite3.connect(db) as connection:
            connection.execute("DROP TABLE deadlock_snapshots")
        with pytest.raises(StoreError, match="no such table: deadlock_snapshots"):
            for record in records:
                store.add_iteration(run_id, record)
            store.flush()
        with pytest.raises(StoreError, match="no such table"):  # the trace cannot be written any more
            store.add_iteration(run_id, records[-1])
        store.finish_run(run_id, None, "failed", 0.1)
    assert rows(db, "SELECT status, iterations FROM runs") == [("failed", 0)]
    assert rows(db, "SELECT count(*) FROM iterations") == [(0,)]


def test_a_failure_not_yet_raised_is_raised_by_finish_run_after_recording_the_status(tmp_path):
    """The writer fails and the run is cut short before any store call noticed: finish_run records the
    'interrupted' status with the stored iterations, then raises the writer's error (never lost)."""
    db = tmp_path / "late.db"
    config = small_config()
    records, _ = learn(config)
    store = open_store(db, background=True, batch_rows=10**9, batch_seconds=10**9)
    run_id = store.begin_run(config)
    store.add_iteration(run_id, records[0])
    store.flush()  # iteration 1 committed by the writer
    with sqlite3.connect(db) as connection:
        connection.execute("DROP TABLE deadlock_snapshots")
    store.add_iteration(run_id, records[1])
    store._hand_over()  # handed over, not waited for
    with pytest.raises(StoreError, match="no such table"):
        store.finish_run(run_id, None, "interrupted", 0.1)
    store.close()
    assert rows(db, "SELECT status, iterations FROM runs") == [("interrupted", 1)]
    assert assert_whole_iterations(db) == [1]


def test_ctrl_c_in_a_run_stores_every_iteration_handed_over_and_says_interrupted(tmp_path):
    """KeyboardInterrupt after iteration 5, one batch per iteration: iterations 1-5 are stored whole."""
    db = tmp_path / "i.db"

    def interrupt_at_five(record, run):
        if record.number == 5:
            raise KeyboardInterrupt

    with open_store(db, background=True, batch_rows=1) as store, pytest.raises(KeyboardInterrupt):
        execute(small_config(), store, interrupt_at_five)
    assert rows(db, "SELECT status, iterations FROM runs") == [("interrupted", 5)]
    assert assert_whole_iterations(db) == [1, 2, 3, 4, 5]


def test_sigint_and_sigterm_sent_to_the_writer_process_itself_change_nothing(tmp_path):
    """SIGINT and SIGTERM straight to the writer process — while it starts (importing) and mid-run — are
    ignored: the run completes with every iteration stored whole, and the writer exits at close()."""
    db = tmp_path / "ignored.db"
    config = small_config()
    records, _ = learn(config)
    with open_store(db, background=True, batch_rows=1) as store:
        process = store._background._process
        for sig in (signal.SIGINT, signal.SIGTERM):  # at once: it is still starting up
            os.kill(process.pid, sig)
        run_id = store.begin_run(config)
        for record in records:
            store.add_iteration(run_id, record)
            if record.number == 2:
                store.flush()  # committed by the writer, which is running by now
                for sig in (signal.SIGINT, signal.SIGTERM):
                    os.kill(process.pid, sig)
        store.finish_run(run_id, None, "complete", 0.1)
        assert process.poll() is None
    assert process.returncode == 0
    assert rows(db, "SELECT status FROM runs") == [("complete",)]
    assert assert_whole_iterations(db) == [record.number for record in records]


class CutSocket:
    """The store's socket, except that the next send writes half its bytes and then Ctrl-C arrives."""

    def __init__(self, sock) -> None:
        self._sock = sock

    def send(self, data) -> int:
        self._sock.send(data[:max(1, len(data) // 2)])
        raise KeyboardInterrupt

    def __getattr__(self, name):
        return getattr(self._sock, name)


def test_a_hand_over_cut_by_ctrl_c_leaves_whole_iterations_and_an_exact_count(tmp_path):
    """A KeyboardInterrupt in the middle of sending a batch: the writer commits the whole batches before
    it and drops the cut one; 'interrupted' counts exactly the stored iterations, with no gap."""
    db = tmp_path / "cut.db"
    config = small_config()
    records, _ = learn(config)
    with open_store(db, background=True, batch_rows=1) as store:
        run_id = store.begin_run(config)
        for record in records[:3]:
            store.add_iteration(run_id, record)
        store._background._sock = CutSocket(store._background._sock)
        with pytest.raises(KeyboardInterrupt):
            store.add_iteration(run_id, records[3])
        store.finish_run(run_id, None, "interrupted", 0.1)
        process = store._background._process
    assert process.poll() is not None
    stored = assert_whole_iterations(db)
    assert stored == list(range(1, len(stored) + 1)) and len(stored) <= 3
    assert rows(db, "SELECT status, iterations FROM runs") == [("interrupted", len(stored))]


def test_ctrl_c_right_after_a_batch_is_handed_over_stores_it_once_and_says_interrupted(tmp_path, monkeypatch):
    """A KeyboardInterrupt just after the writer process was handed a batch, before the store forgot it:
    the batch is committed once (not written again by finish_run, which failed on the duplicate key and
    left the run 'running'), and the run is 'interrupted' with exactly the stored iterations."""
    db = tmp_path / "handed.db"
    handed = background_module.BackgroundWriter.submit

    def submit_then_interrupt(self, entries):
        handed(self, entries)
        if self._handed == 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(background_module.BackgroundWriter, "submit", submit_then_interrupt)
    with open_store(db, background=True, batch_rows=1) as store, pytest.raises(KeyboardInterrupt):
        execute(small_config(), store)
    assert rows(db, "SELECT status, iterations FROM runs") == [("interrupted", 3)]
    assert assert_whole_iterations(db) == [1, 2, 3]


def test_ctrl_c_while_the_writer_process_starts_leaves_no_writer_process(tmp_path, monkeypatch):
    """SIGINT while the writer process is being started (blocked until it runs): the KeyboardInterrupt
    comes out of open_store, and the writer process, sent nothing yet, is already gone."""
    started = []
    popen = subprocess.Popen

    def popen_then_sigint(*args, **kwargs):
        started.append(popen(*args, **kwargs))
        signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)  # blocked here: it waits
        return started[-1]

    monkeypatch.setattr(subprocess, "Popen", popen_then_sigint)
    with pytest.raises(KeyboardInterrupt):
        open_store(tmp_path / "starting.db", background=True)
    assert len(started) == 1 and started[0].poll() is not None


@pytest.fixture
def reap():
    """``reap(process)``: SIGKILL the process group of ``process`` after the test if it still runs, so a
    test that fails (a run that did not stop, say) leaves no run computing behind it."""
    processes = []
    yield processes.append
    for process in processes:
        if process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
            process.communicate()


def start_run(db: Path, reap, prefix: list[str] | None = None) -> tuple[subprocess.Popen, list[int]]:
    """A `truss-des run` (behind ``prefix``, a command that execs it) that has stored some iterations;
    returns it and its writer process."""
    process = subprocess.Popen([*(prefix or []), EXE, "run", "--db", str(db), *ENDLESS], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)  # a group of its own
    reap(process)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and process.poll() is None:
        if db.exists():
            try:
                with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as connection:
                    if connection.execute("SELECT count(*) FROM iterations").fetchone()[0] > 0:
                        break
            except sqlite3.OperationalError:
                pass
        time.sleep(0.05)
    time.sleep(0.5)
    assert process.poll() is None, process.communicate()
    writers = children(process.pid)
    assert len(writers) == 1, writers
    return process, writers


def wait_gone(pids: list[int], seconds: float = 30) -> None:
    deadline = time.monotonic() + seconds
    while any(alive(pid) for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(alive(pid) for pid in pids), f"writer process left behind: {pids}"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_kill_9_of_a_run_leaves_whole_iterations_and_no_writer_process(tmp_path, reap):
    """SIGKILL of `truss-des run` mid-run: its writer process exits by itself, the database is intact,
    holds whole iterations only (numbered 1..n), and the run says 'running' (the process died)."""
    db = tmp_path / "killed.db"
    process, writers = start_run(db, reap)
    process.kill()
    process.communicate(timeout=30)
    wait_gone(writers)
    stored = assert_whole_iterations(db)
    assert stored and stored == list(range(1, len(stored) + 1))
    assert rows(db, "SELECT status FROM runs") == [("running",)]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_sigint_of_a_run_exits_130_interrupted_with_the_stored_count_and_no_writer_process(tmp_path, reap):
    """SIGINT to the run's whole process group (what Ctrl-C in a terminal does): exit 130, status
    'interrupted' whose iterations equal the stored ones, and the writer process has exited."""
    db = tmp_path / "stopped.db"
    process, writers = start_run(db, reap)
    os.killpg(process.pid, signal.SIGINT)
    out, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    wait_gone(writers, 5)
    stored = assert_whole_iterations(db)
    assert rows(db, "SELECT status, iterations FROM runs") == [("interrupted", len(stored))]
    assert stored == list(range(1, len(stored) + 1)) and stored


# `truss-des run` with SIGINT sent to itself from inside an HOSV's SimPy process, just after the
# iteration's end event was scheduled (the first deadlock from iteration AT on). SimPy catches the
# KeyboardInterrupt as the process's failure, and env.run(until=end) returns at the end event first, so
# it is never raised: the run went on to its budget (here 10^6 iterations) as if no signal had come.
SIGINT_INSIDE_SIMPY = """
import os, signal, sys
from truss_des.sim import world
from truss_des.cli.main import app

AT = int(sys.argv.pop(1))
state = {"iteration": 0, "sent": False}
init, declare = world.World.__init__, world.World.declare_deadlock

def counted(self, *args, **kwargs):
    state["iteration"] += 1
    init(self, *args, **kwargs)

def declare_then_sigint(self, hosv):
    declare(self, hosv)
    if state["iteration"] >= AT and not state["sent"]:
        state["sent"] = True
        print(f"SIGINT in iteration {state['iteration']}", file=sys.stderr, flush=True)
        os.kill(os.getpid(), signal.SIGINT)  # handled at once, in this HOSV's SimPy process

world.World.__init__, world.World.declare_deadlock = counted, declare_then_sigint
app(prog_name="truss-des")
"""


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_sigint_that_simpy_swallows_still_stops_the_run_before_storing_the_cut_iteration(tmp_path, reap):
    """The SIGINT lands where SimPy swallows its KeyboardInterrupt: the run still exits 130 at once,
    'interrupted' with iterations 1..K-1 stored (K, cut where SimPy caught it, is not), no writer left."""
    db = tmp_path / "swallowed.db"
    process = subprocess.Popen([sys.executable, "-c", SIGINT_INSIDE_SIMPY, "400", "run", "--db", str(db), *ENDLESS],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    reap(process)
    writers: set[int] = set()  # its writer process (not `git rev-parse`, which begin_run runs too)
    deadline = time.monotonic() + 60
    while process.poll() is None and time.monotonic() < deadline:
        writers.update(pid for pid in children(process.pid) if b"truss_des.db.background" in cmdline(pid))
        time.sleep(0.02)
    out, err = process.communicate(timeout=1)
    assert process.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    cut = int(err.split("SIGINT in iteration ")[1].split()[0])
    stored = assert_whole_iterations(db)
    assert stored == list(range(1, cut))
    assert rows(db, "SELECT status, iterations FROM runs") == [("interrupted", cut - 1)]
    assert len(writers) == 1, writers
    wait_gone(list(writers), 5)


def cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


IGNORING_SIGINT = [sys.executable, "-c",
                   "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); os.execv(sys.argv[1], sys.argv[1:])"]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_a_run_started_with_sigint_ignored_keeps_ignoring_it_and_stops_on_sigterm(tmp_path, reap):
    """Started with SIGINT ignored (a shell's background job without job control: how the Ctrl-C test
    once waited 60 s for a run that went on): SIGINT is left ignored, as whoever started it asked, and
    SIGTERM stops it as usual — exit 130, 'interrupted' with the stored count, no writer left."""
    db = tmp_path / "ignoring.db"
    process, writers = start_run(db, reap, IGNORING_SIGINT)
    os.killpg(process.pid, signal.SIGINT)
    time.sleep(1)
    assert process.poll() is None
    os.killpg(process.pid, signal.SIGTERM)
    out, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    wait_gone(writers, 5)
    stored = assert_whole_iterations(db)
    assert rows(db, "SELECT status, iterations FROM runs") == [("interrupted", len(stored))]
