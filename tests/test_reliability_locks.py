"""Connecting never releases the file locks of this process's other SQLite connections.

POSIX record locks belong to a process, not to a descriptor: closing *any* descriptor of a file releases
every lock the process holds on it. SQLite guards its own descriptors against that, not ours. The
database handle once read a file's header with ``open()`` before every connection; with a store
connection open in the same process (a sweep's store during each merge), that close silently dropped
the store's shared lock, so another process's connection closing next believed itself the last one,
checkpointed, and deleted the WAL under the store: a sweep read by the ``sqlite3`` shell (or any
read-write connection) died with ``disk I/O error``, and concurrent runs lost committed iterations.

The first test shows the mechanism itself, deterministically: the WAL must survive another process's
close while a connection of ours is open. The second is what a user did: read a live sweep's file with a
plain read-write ``sqlite3`` connection in a loop; the sweep must finish with every run whole.
"""

from __future__ import annotations

import sqlite3
import subprocess
import sys
import time
from pathlib import Path

from truss_des.db.database import Database
from truss_des.db.store import open_store

EXE = str(Path(sys.executable).with_name("truss-des"))
CLOSER = ("import sqlite3, sys; c = sqlite3.connect(sys.argv[1]); "
          "c.execute('SELECT count(*) FROM runs').fetchall(); c.close()")


def test_another_process_closing_does_not_delete_the_wal_under_a_connection_of_ours(tmp_path):
    db = tmp_path / "held.db"
    with open_store(str(db)):
        pass
    held = sqlite3.connect(db)
    try:
        held.execute("SELECT count(*) FROM runs").fetchall()  # in WAL mode an open connection keeps the WAL
        wal = tmp_path / "held.db-wal"
        assert wal.exists()
        for options in ({"check_schema": True}, {"read_only": True, "must_exist": True}):
            with Database.of(db).connect(**options):  # each checks the file before connecting
                pass
            subprocess.run([sys.executable, "-c", CLOSER, str(db)], check=True, timeout=60)
            assert wal.exists(), f"another process's close deleted the WAL under our connection ({options})"
        held.execute("CREATE TABLE kept (x)")  # the held connection still writes, and what it wrote stays
        held.execute("INSERT INTO kept VALUES ('yes')")
        held.commit()
    finally:
        held.close()
    with sqlite3.connect(db) as check:
        assert check.execute("SELECT x FROM kept").fetchall() == [("yes",)]
        assert check.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def test_a_live_sweep_read_by_a_plain_read_write_connection_finishes_whole(tmp_path):
    db = tmp_path / "live.db"
    sweep = subprocess.Popen([EXE, "sweep", "--methods", "c,e", "--hosv", "5,6", "--seeds", "3", "--workers", "2",
                              "--set", "convergence.max_iterations=150", "--quiet",
                              "--db", str(db)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    reads = 0
    deadline = time.monotonic() + 300
    while sweep.poll() is None and time.monotonic() < deadline:
        try:
            connection = sqlite3.connect(db, timeout=30)  # read-write, as the sqlite3 shell opens a file
            connection.execute("SELECT count(*) FROM runs").fetchall()
            connection.execute("SELECT count(*) FROM iterations").fetchall()
            connection.close()
            reads += 1
        except sqlite3.OperationalError:
            pass  # before the sweep created its schema
        time.sleep(0.5)
    out, err = sweep.communicate(timeout=300)
    assert sweep.returncode == 0, err
    assert "disk I/O error" not in err and reads > 0
    with sqlite3.connect(db) as check:
        runs = check.execute("SELECT id, status, iterations FROM runs").fetchall()
        counts = dict(check.execute("SELECT run_id, count(*) FROM iterations GROUP BY run_id").fetchall())
        assert check.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    assert len(runs) == 12 and all(status == "complete" for _, status, _ in runs)
    assert all(counts.get(run_id) == iterations for run_id, _, iterations in runs)
